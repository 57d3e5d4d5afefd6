"""The plant and everything derived from it symbolically: the model (plant), its derivations
(decomposition, f1, f2, zero dynamics), the reference trajectory, the networks' signal names,
the SymPy bridge and the stability analysis. The single source of truth of the package."""
