"""``rover-hil faults``: the faults `emulate --fault` and scenario files can inject."""

from __future__ import annotations

import json

import click

from rover_hil.fault_catalog import KINDS, LAYERS


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print the catalog as JSON.")
def faults(as_json):
    """The faults the emulated boards can inject, by layer.

    For each: the layer it acts in, the links it exists on, its parameters with unit,
    range and default. A spec is KIND[:PARAM=VALUE[,PARAM=VALUE...]][@START_S[+DURATION_S]]
    (board time; no @: from t = 0 for the whole run), e.g. byte_loss:rate=0.01@2+3,
    encoder_stuck:wheel=fl@4, board_reset@5."""
    rows = [kind.describe() for kind in KINDS.values()]
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    for layer in LAYERS:
        click.echo(f"{layer}:")
        for kind in (k for k in KINDS.values() if k.layer == layer):
            where = "" if layer != "link" else f", {' and '.join(kind.links)}"
            instant = ", instant" if kind.instant else ""
            click.echo(f"  {kind.name}  ({layer}{where}{instant})")
            click.echo(f"      {kind.description}")
            for param in kind.params:
                default = "" if param.default is None else f", default {_text(param.default)}"
                click.echo(f"      {param.name}: {param.range_text()}{default}  {param.description}")


def _text(value) -> str:
    return value if isinstance(value, str) else f"{value:g}"


commands = [faults]
