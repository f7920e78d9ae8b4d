"""The human side: gesture recognition, keyboard operator, scripted operators."""
