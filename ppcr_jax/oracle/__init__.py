"""The same closed loop on MuJoCo C (numpy controller): the oracle of the tests and the
Python-loop speed peer of the benchmarks (``mjc``)."""
