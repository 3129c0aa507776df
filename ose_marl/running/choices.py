"""What an experiment can be asked for: the backends, the engines and the most runs of one
configuration. A module of constants that imports nothing, so that the command line's
``--help`` shows them without loading the runners (numpy, polars, numba)."""

#: Where the runs happen (:func:`ose_marl.running.backends.make_backend`).
BACKENDS = ("local", "ray")
#: How a run is computed: the compiled engine or the PettingZoo reference loop.
ENGINES = ("fast", "pettingzoo")
#: The most runs of one configuration (``--runs``, a sweep file's ``runs``): far beyond any use.
MAX_RUNS = 1_000_000
