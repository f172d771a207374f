"""Method modules the tests load by ``module:object`` path (never registered by the package)."""
