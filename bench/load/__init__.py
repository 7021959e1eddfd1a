"""The parts of ``bench/bench_load.py``: the fake sensor, the accounting, the report."""
