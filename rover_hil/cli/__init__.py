"""The ``rover-hil`` command: a thin layer over the library.

Each subcommand lives in its own module, imported only when that subcommand runs, so
that ``rover-hil drive`` does not pay for scipy's statistics or matplotlib. User errors
become one clear sentence and a non-zero exit (click's ``UsageError`` /
``ClickException``), never a traceback.
"""

from __future__ import annotations

import importlib

import click

from rover_hil import __version__

# command name → the module of this package that defines it (in its ``commands`` list)
_COMMANDS = {
    "wheel": "wheel",
    "paper": "paper",
    "effects": "effects",
    "faults": "faults",
    "discrepancy": "discrepancy",
    "emulate": "emulate",
    "drive": "drive",
    "demo": "demo",
    "can-decode": "can_decode",
    "campaign": "campaign",
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx):
        return list(_COMMANDS)

    def get_command(self, ctx, name):
        module_name = _COMMANDS.get(name)
        if module_name is None:
            return None
        module = importlib.import_module(f"{__name__}.{module_name}")
        return next(c for c in module.commands if c.name == name)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="rover-hil")
def main() -> None:
    """Hardware-in-the-loop harness for planetary-rover traction control."""
