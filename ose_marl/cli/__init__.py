"""The ``ose-marl`` command line: parse, build configurations, call the library, print.

Commands: ``train`` (one run, the main job), ``experiment`` (many runs of several configurations),
``table1`` (the paper's protocol), ``sweep`` (a grid of configurations from a file), ``ablation``
and ``scaling`` (the studies), ``maps``, ``inspect`` and ``view`` (recordings). Every command that
runs an experiment takes the backend flags of :func:`add_backend_flags` (``--backend local|ray``,
``--address``). The flags of every configuration field are generated from the dataclasses of
:mod:`ose_marl.config`, their help from the fields' ``help`` metadata, and the paper's symbol of a
field is an alias (``--h``).

A user mistake prints one line ``ose-marl: error: <message>`` to stderr and exits with status 2;
so does a file that cannot be written (named, with the system's reason). Ctrl-C prints what was
kept and exits with 130, also when the shell started the command with Ctrl-C ignored (a
background job); a closed output pipe (``| head``) ends the command quietly.

One module per group of commands, over the pieces they share:

- :mod:`ose_marl.cli.options`: the parser class, configuration flags generated from the config
  dataclasses, argument types, the experiment and backend flags;
- :mod:`ose_marl.cli.train_command`: ``train``;
- :mod:`ose_marl.cli.study_commands`: ``experiment``, ``table1``, ``ablation``, ``sweep``,
``scaling``;
- :mod:`ose_marl.cli.world_commands`: ``maps``;
- :mod:`ose_marl.cli.recording_commands`: ``inspect``, ``view``, ``compare``;
- :mod:`ose_marl.cli.main`: the top-level parser and :func:`main`, which turns user mistakes
  into one line and exit status 2.

A new command is a module with its ``command_*`` handler and an ``add_parser(commands)`` that
declares its flags, registered in :func:`ose_marl.cli.main.build_parser`. Building the parsers
loads no numpy, polars, numba, scipy, matplotlib, rerun or PettingZoo (``ose-marl --help`` starts
at once; ``tests/test_cli_startup.py``): a command module imports what its handler runs inside
the handler.
"""

from ose_marl.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
