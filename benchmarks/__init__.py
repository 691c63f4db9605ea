"""Benchmarks of skidsteer-cosim against its peers; run ``python -m benchmarks.run --help``.

Every figure is printed next to its peers measured in the same run, as a ratio; every peer
computes the same equations (right-hand sides generated from the blocks' symbolic source) and
its deviation from the reference (the Python monolithic engine) is printed with it.
"""
