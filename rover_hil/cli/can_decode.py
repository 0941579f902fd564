"""``rover-hil can-decode``: a recorded CAN log in the station's CSV log format."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command("can-decode")
@click.argument("log", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The CSV to write: the columns of `rover-hil drive --log`.")
@click.option("--can-node", type=click.IntRange(1, 15), default=1, show_default=True,
              help="The boards' node number.")
@click.option("--json", "as_json", is_flag=True, help="Print the counts as JSON.")
def can_decode(log, out_path, can_node, as_json):
    """Decode LOG, a CAN log of any format python-can reads (candump .log, .asc, .blf, .csv,
    .trc, ... from `drive --can-log`, `python -m can.logger` or `candump -l`), into the
    CSV log `drive --log` writes: every message of board node --can-node, host commands as
    tx rows, board replies as rx rows, broken messages as error rows."""
    from rover_hil.host.can_replay import CanLogError, replay_can_log
    from rover_hil.outputs import OutputError, atomic_path

    try:  # written whole or not at all: a log that fails half-way leaves no partial CSV
        with atomic_path(out_path, "CSV log") as temporary, \
                open(temporary, "w", newline="") as stream:
            summary = replay_can_log(log, stream, can_node)
    except OutputError as exc:
        raise click.ClickException(str(exc)) from None
    except OSError as exc:
        raise click.ClickException(f"cannot write {out_path}: {exc.strerror}") from None
    except CanLogError as exc:
        raise click.ClickException(str(exc)) from None
    summary["out"] = str(out_path)
    if as_json:
        click.echo(json.dumps(summary))
        return
    click.echo(f"{summary['can_frames']} CAN frames: {summary['frames_tx']} host messages, "
               f"{summary['frames_rx']} board messages; incomplete {summary['incomplete_messages']}, "
               f"stray segments {summary['stray_segments']}, length errors "
               f"{summary['length_errors']}, seq gaps {summary['seq_gaps']}, frames of other "
               f"nodes {summary['foreign_frames']} -> {out_path}")


commands = [can_decode]
