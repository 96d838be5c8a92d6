"""The ``tmem`` command line: thin verbs over scenario loading, simulation and outputs.

Exit codes: 0 OK, 2 bad input (an invalid scenario or override; nothing is written).
stdout carries results only; messages go to stderr.
"""

from __future__ import annotations

import os

# Before anything imports taichi: keep its banner off stdout (``--json`` prints JSON only).
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import contextlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Annotated, Optional  # noqa: E402

import typer  # noqa: E402

from .scenario import ScenarioError, load_scenario  # noqa: E402

app = typer.Typer(
    help="tmem: moving-element train-track simulator for hanging sleepers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


@app.callback()
def _root() -> None:
    """tmem: moving-element train-track simulator for hanging sleepers."""


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send everything written to stdout, by Python or by native code (Taichi's logger
    writes to file descriptor 1), to stderr while the block runs."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        saved = None
    # Swap sys.stdout only where it is not file descriptor 1 already (e.g. a test runner's
    # capture): Taichi reports a replaced sys.stdout as a "graphical python shell".
    swap = contextlib.redirect_stdout(sys.stderr) if sys.stdout is not sys.__stdout__ else contextlib.nullcontext()
    try:
        if saved is not None:
            os.dup2(2, 1)
        with swap:
            yield
    finally:
        sys.stdout.flush()
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


def _fmt_force(value: float | None) -> str:
    return "n/a" if value is None else f"{value / 1e3:.2f} kN"


def _fmt(value: float | None, spec: str = ".3f") -> str:
    return "n/a" if value is None else format(value, spec)


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML file (see scenarios/).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")],
    set_: Annotated[
        Optional[list[str]],
        typer.Option(
            "--set",
            help="Override a scenario key, dotted.key=value (value read as TOML), repeatable.",
        ),
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
) -> None:
    """Run one deterministic case; write timeseries.parquet and summary.json into --out."""
    try:
        model, resolved = load_scenario(scenario, set_ or ())
    except ScenarioError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None

    from .outputs import write_run
    from .simulate import run as simulate_run

    if json_out:
        with _stdout_to_stderr():
            result = simulate_run(model)
            summary = write_run(result, out, resolved)
        typer.echo(json.dumps(summary))
    else:
        result = simulate_run(model)
        summary = write_run(result, out, resolved)
        _print_summary(model.name, resolved, summary, out)
    if summary["diverged"]:
        typer.echo("warning: the solution diverged; its statistics are meaningless", err=True)


def _print_summary(name: str, resolved: dict, summary: dict, out: Path) -> None:
    static = summary["static_wheel_load_N"]
    per_wheel = ", ".join(_fmt(d) for d in summary["daf_per_wheel"])
    typer.echo(f"scenario           {name} at {resolved['speed_kmh']:.1f} km/h")
    typer.echo(f"static wheel load  {_fmt_force(static)}")
    typer.echo(f"max contact force  {_fmt_force(summary['max_contact_force_N'])}")
    typer.echo(f"DAF                {_fmt(summary['daf'])} (per wheel: {per_wheel})")
    typer.echo(f"contact lost       {'yes' if summary['contact_lost'] else 'no'}")
    typer.echo(f"written            {out / 'timeseries.parquet'}, {out / 'summary.json'}")


def main() -> None:
    """Console-script entry point (``tmem``)."""
    app()


if __name__ == "__main__":
    main()
