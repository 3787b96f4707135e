"""Riemannian geometry used by RFMP: manifolds, the geodesic probability path, base distributions, ODE solvers.

Time convention, everywhere in this package: t = 0 is the base sample, t = 1 is the data.
"""
