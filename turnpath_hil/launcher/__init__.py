"""The launcher side of ``turnpath-hil run``: the processes of a run and the drive that judges it.

Modules, each one responsibility (import the one you need; this package re-exports nothing):

- :mod:`turnpath_hil.launcher.children`: the child processes (command lines, logs, the simulator's
  ready pipe, stopping them); no zenoh.
- :mod:`turnpath_hil.launcher.monitor`: what the launcher watches on the bus (each robot's traffic,
  the liveliness tokens).
- :mod:`turnpath_hil.launcher.stack`: :class:`~turnpath_hil.launcher.stack.Stack`, the processes and
  the launcher's session (handshake steps 1-3 of docs/protocol.md, "Under run").
- :mod:`turnpath_hil.launcher.drive`: one scenario driven over a started stack and judged (steps
  4-5), and :func:`~turnpath_hil.launcher.drive.run_closed_loop`, the two in a row.
- :mod:`turnpath_hil.launcher.warm`: warm workers, a stack kept from scenario to scenario.
- :mod:`turnpath_hil.launcher.handle`: :class:`~turnpath_hil.launcher.handle.Launch`, a run in the
  background of this process (``turnpath_hil.launch()``).

The command line (argparse) is :mod:`turnpath_hil.commands.run`; nothing here imports
:mod:`turnpath_hil.commands`. (The package is not called ``launch``: ``import turnpath_hil.launch``
would replace the public function ``turnpath_hil.launch`` with the module, for everyone.)

:data:`PARENT_ENV` is the one thing both sides of a run share: the launcher puts its pid there in
every child's environment, and the child's command line (:func:`turnpath_hil.cli.tie_to_parent`)
asks the kernel to end it with that parent. This file imports nothing, so every child reads it
for free.
"""

#: Set by the launcher in its children's environment: the pid the child must not outlive.
PARENT_ENV = "TURNPATH_HIL_PARENT_PID"

__all__ = ["PARENT_ENV"]
