"""The model-agnostic math of Lemma 1 and Problem 1: the free-energy integrated policy."""
