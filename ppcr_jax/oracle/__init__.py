"""The same closed loop on MuJoCo C: the oracle of the tests and the Python-loop speed
peer of the benchmarks (``mjc``: its own plant and ``mj_step`` integration around the
numpy controller ``control.NumpyController``; ``plant``: its own perturbed plant)."""
