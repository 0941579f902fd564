"""``rover-hil effects``: the library of named effects a wheel model can switch on."""

from __future__ import annotations

import json

import click

from rover_hil.wheel.effects import LIBRARY


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print the library as JSON.")
def effects(as_json):
    """The library of named effects the discrepancy workflow tests.

    For each: its main parameter with unit, the neutral default (the effect is absent
    there), a physically plausible range, the channels it acts on, and its source."""
    rows = [effect.describe() for effect in LIBRARY.values()]
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    for row in rows:
        click.echo(f"{row['name']}  ({row['scope']})")
        click.echo(f"    parameter {row['parameter']} [{row['unit']}], default {row['default']:g},"
                   f" range {row['range'][0]:g} … {row['range'][1]:g}")
        click.echo(f"    acts on {', '.join(row['channels'])}")
        click.echo(f"    {row['description']}")
        click.echo(f"    source: {row['source']}")


commands = [effects]
