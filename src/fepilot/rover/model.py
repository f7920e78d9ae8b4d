"""The learned generative state model q(x'|x,u) = N(mu_q, sigma^2 I) (Sec. "Control Pipeline").

mu_q is an affine regression from the features [d, phi, v, omega, dt] to [d', phi'], stored as
an .npz file with arrays ``coef`` (2, 5) and ``intercept`` (2,): the authors' file format, so
either file loads.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: The feature order of the regression.
FEATURES: tuple[str, ...] = ("d", "phi", "v", "omega", "dt")


def default_model_path() -> Path:
    """The model shipped with the package (reproducible with ``fepilot train-model``)."""
    return Path(str(resources.files("fepilot.rover") / "data" / "generative_model.npz"))


@dataclass(frozen=True)
class LinearStateModel:
    """q(x'|x,u) = N(coef [d, phi, v, omega, dt] + intercept, sigma^2 I).

    Attributes
    ----------
    coef : array (2, 5)
    intercept : array (2,)
    dt : float
        The control period fed as the fifth feature, s.
    sigma : float
        Standard deviation of q(x'|x,u).
    """

    coef: FloatArray
    intercept: FloatArray
    dt: float = 0.2
    sigma: float = 0.1

    def __post_init__(self) -> None:
        coef = np.asarray(self.coef, dtype=np.float64)
        intercept = np.asarray(self.intercept, dtype=np.float64)
        if coef.shape != (2, 5) or intercept.shape != (2,):
            raise ValueError(
                f"generative model must have coef (2, 5) and intercept (2,), got "
                f"{coef.shape} and {intercept.shape}"
            )
        if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(intercept))):
            raise ValueError("generative model coefficients contain NaN or inf")
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "intercept", intercept)

    def mean(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """mu_q, (N, 2) x (M, 2) -> (N, M, 2) (or (M, 2) for a single state)."""
        x = np.asarray(x, dtype=np.float64)
        A_x, A_u, a_dt = self.coef[:, 0:2], self.coef[:, 2:4], self.coef[:, 4]
        from_u = u @ A_u.T + (self.dt * a_dt + self.intercept)  # (M, 2)
        from_x = x @ A_x.T  # (N, 2) or (2,)
        return np.asarray(from_x[..., None, :] + from_u, dtype=np.float64)

    @classmethod
    def load(
        cls, path: str | Path | None = None, dt: float = 0.2, sigma: float = 0.1
    ) -> LinearStateModel:
        """Load a model file (``None``: the shipped default).

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        ValueError
            If it is not a readable .npz with ``coef`` (2, 5) and ``intercept`` (2,).
        """
        p = default_model_path() if path is None or str(path) == "" else Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"generative model file not found: {p}")
        try:
            with np.load(p, allow_pickle=False) as data:
                if "coef" not in data or "intercept" not in data:
                    raise ValueError(
                        f"generative model file {p} lacks 'coef' or 'intercept' "
                        f"(has {sorted(data.files)})"
                    )
                coef, intercept = np.array(data["coef"]), np.array(data["intercept"])
        except (OSError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"generative model file {p} is not a valid .npz: {exc}") from exc
        try:
            if intercept.size == 2:  # accept (2,) and (1, 2)
                intercept = intercept.reshape(2)
            return cls(coef=coef, intercept=intercept, dt=dt, sigma=sigma)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Write the .npz deterministically (fixed archive timestamps): same model, same bytes."""
        write_npz_deterministic(Path(path), coef=self.coef, intercept=self.intercept)


def write_npz_deterministic(path: Path, **arrays: FloatArray) -> None:
    """Write an uncompressed .npz whose bytes depend on the arrays only."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
