"""Plain NumPy re-implementations of rgc's C++ core, written from the paper's equations.

They are the test oracles (and benchmark baselines) of the compiled parts; each module imports
only NumPy/SciPy. Modules: :mod:`rgc.reference.trajectory`, :mod:`rgc.reference.estimator`.
"""
