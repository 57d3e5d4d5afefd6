"""The controller closed around the plant: the symbolic closed loop and the order of its
numeric vectors."""
