"""Structure-aware mutation fuzzing of bonevat's readers: the mutator, the oracle and a worker pool.

Shared by ``tests/test_fuzz.py``, ``tests/fuzz_cases/`` and ``bench/bench_fuzz.py``.
"""
