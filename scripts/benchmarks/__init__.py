"""The pieces of ``scripts/bench.py``, one module per subject: ``common`` (paths, targets,
timing, markdown), ``collision``, ``episodes``, ``memory``, ``profile`` and ``page``
(``docs/benchmarks.md``). ``scripts/bench.py`` finds this package because Python puts a
script's own folder first on ``sys.path``; the modules import each other relatively."""
