"""``rover-hil paper``: reproduce the paper's figures as CSV and PNG."""

from __future__ import annotations

from pathlib import Path

import click

from rover_hil.outputs import OutputError, prepare_folder
from rover_hil.reports import paper as reproductions
from rover_hil.wheel.errors import ModelFileError
from rover_hil.wheel.model import load_model

from .options import load_params


def format_rmse_table(rows: list[dict]) -> str:
    loads = reproductions.PAPER_LOADS_N
    head = f"{'model variant':28s}" + "".join(
        f"  {'RMSE meas ' + f'{w:g}N':>15s}  {'RMSE curve ' + f'{w:g}N':>16s}  {'peak ' + f'{w:g}N':>10s}"
        for w in loads)
    lines = [head, "-" * len(head)]
    for row in rows:
        lines.append(f"{row['variant']:28s}" + "".join(
            f"  {row[f'rmse_experiment_{w:g}N']:15.2f}  {row[f'rmse_theory_curve_{w:g}N']:16.2f}"
            f"  {row[f'peak_dp_{w:g}N']:10.2f}" for w in loads))
    return "\n".join(lines)


@click.command()
@click.argument("which", type=click.Choice([*reproductions.FIGURES, "all"]))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("paper-out"), show_default=True, help="Folder for CSV and PNG files.")
@click.option("--params", "params_name", default="paper-dry-sand", show_default=True,
              help="A named parameter set or a TOML file.")
@click.option("--model", "model_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="A fitted model.json to overlay on Fig. 6.")
@click.option("--force", is_flag=True,
              help="Write into --out even if it already holds files (they are replaced).")
def paper(which, out_dir, params_name, model_file, force):
    """Reproduce fig4, fig5, fig6, fig10 or all of them.

    Each file is written whole (a temporary file renamed into place); an --out folder
    that already holds files is refused unless --force, and symbolic links are never
    written through."""
    parameters = load_params(params_name)
    model = None
    if model_file is not None:
        model = _load_model(model_file)
    try:
        prepare_folder(out_dir, force=force)
    except OutputError as exc:
        raise click.ClickException(str(exc)) from None
    names = list(reproductions.FIGURES) if which == "all" else [which]
    for name in names:
        kwargs = {"model": model} if name == "fig6" else {}
        figure = reproductions.FIGURES[name](parameters, **kwargs)
        csv_path, png_path = out_dir / f"{name}.csv", out_dir / f"{name}.png"
        try:
            figure.write_csv(csv_path)
            reproductions.plot(figure, png_path)
        except OutputError as exc:
            raise click.ClickException(str(exc)) from None
        click.echo(f"{name}: {figure.title} -> {csv_path}, {png_path}")
        for note in figure.notes:
            click.echo(f"  {note}")
        if "rmse" in figure.tables:
            click.echo("\nDrawbar pull RMSE (N) against the paper's Fig. 6:")
            click.echo(format_rmse_table(figure.tables["rmse"]))
            click.echo("")


def _load_model(path: Path):
    try:
        return load_model(path)
    except ModelFileError as exc:
        raise click.BadParameter(str(exc), param_hint="--model") from None


commands = [paper]
