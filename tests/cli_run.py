"""Running the ``ose-marl`` command line in the test's own process."""

from __future__ import annotations

from ose_marl.cli import main


def run(argv, capsys):
    """``main(argv)`` in this process: (exit status, stdout, stderr)."""
    try:
        status = main([str(arg) for arg in argv])
    except SystemExit as exit_:  # argparse: --help, --version and its own usage errors
        status = exit_.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err
