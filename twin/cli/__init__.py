"""The ``twin`` command line: argument parsing, the commands, console output and run folders.

What it is: the only package that parses arguments or prints. ``main`` builds the parser from
each command module's ``register``; ``commands`` (simulate, model, view, the plant and controller
the flags name), ``compare`` (compare, sweep), ``trajectory``, ``identify``, ``rig`` (emulate,
``--rig PORT``), ``config`` (one flag per config field), ``runfolder`` and ``output``.

May import: everything (``twin.physics``, ``twin.experiments``, ``twin.figures``, ``twin.viz``,
``twin.ident``, ``twin.rig``, ``controllers``). Nothing outside ``twin.cli`` imports it.
"""

from twin.cli import signals as _signals

if _signals.running_as_program():  # before the heavy imports: a Ctrl-C there ends cleanly
    _signals.install(defer=True)

from twin.cli.main import UserError, build_parser, main

__all__ = ["UserError", "build_parser", "main"]
