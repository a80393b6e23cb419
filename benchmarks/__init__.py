"""seqmarl's benchmarks: one script per study (``python benchmarks/<name>.py``) and the real-env
suite, a package (``python -m benchmarks.suite``); run them from the repository root."""
