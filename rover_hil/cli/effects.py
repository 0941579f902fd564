"""``rover-hil effects``: the libraries of named effects: of the wheel–soil contact (the
single-wheel workflow, and the plant through a model.json) and of the whole rover (the
plant runs them with ``emulate --effect``; the workflow on run logs fits them)."""

from __future__ import annotations

import json

import click

from rover_hil.plant.effects import LIBRARY as ROVER_EFFECTS
from rover_hil.wheel.effects import LIBRARY


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print the libraries as JSON.")
def effects(as_json):
    """The libraries of named effects the discrepancy workflow tests.

    For each: its main parameter with unit, the neutral default (the effect is absent
    there), a physically plausible range, the channels it acts on, and its source.
    Wheel effects act on one wheel's contact with the soil (`discrepancy DATA.csv`);
    rover effects on the whole rover, its motors, sensors and ground (`discrepancy LOG.csv
    --kind run`, `emulate --effect NAME=VALUE`), some with more than one parameter."""
    rows = ([{**effect.describe(), "acts_on": "wheel"} for effect in LIBRARY.values()]
            + [effect.describe() for effect in ROVER_EFFECTS.values()])
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    for title, kind in (("Wheel effects (single-wheel data)", "wheel"),
                        ("Rover effects (run logs, emulate --effect)", "rover")):
        click.echo(title)
        for row in (r for r in rows if r["acts_on"] == kind):
            click.echo(f"  {row['name']}  ({row['scope']})")
            for p in row.get("parameters") or [{**row, "name": row["parameter"]}]:
                click.echo(f"      parameter {p['name']} [{p['unit']}], default {p['default']:g},"
                           f" range {p['range'][0]:g} … {p['range'][1]:g}")
            click.echo(f"      acts on {', '.join(row['channels'])}")
            click.echo(f"      {row['description']}")
            click.echo(f"      source: {row['source']}")


commands = [effects]
