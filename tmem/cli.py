"""The ``tmem`` command line: thin verbs over scenario loading, simulation and outputs.

Exit codes (every command):

* 0: done;
* 1: ``tmem verify``: a check failed;
* 2: bad input: an invalid scenario, override or option, or an ``--out`` that cannot be used
  (nothing is written);
* 3: the simulation diverged: the run (``tmem run``), or every sample or instance
  (``tmem montecarlo``, ``tmem sweep``); its outputs are written with null results and the
  reason (what left its bound at which step);
* 130: interrupted (Ctrl-C); ``tmem montecarlo --resume`` completes the run.

``--out``: the same rule on ``run``, ``montecarlo`` and ``sweep``: default
``out/<scenario stem>/<command>`` (e.g. ``out/paper_4_2_case1/run``); a missing or empty
directory; a command's previous outputs are replaced only with ``--overwrite``; other files
are never touched (tmem.io.outdir). stdout carries results only; messages go to stderr.

Help: ``-h`` or ``--help`` on every command; arguments are shown by name (``SCENARIO``),
options with their defaults; ``rich_markup_mode=None`` keeps bracketed words such as
``tmem[dask]`` or ``[km/h]`` as written.
"""

from __future__ import annotations

import os

# Before anything imports taichi: keep its banner off stdout (``--json`` prints JSON only).
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import contextlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Annotated, Optional  # noqa: E402

import typer  # noqa: E402
from typer.core import TyperArgument, TyperCommand  # noqa: E402

from . import __version__  # noqa: E402
from .scenario import ScenarioError, load_scenario  # noqa: E402

app = typer.Typer(
    help="tmem: moving-element train-track simulator for hanging sleepers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


class _Command(TyperCommand):
    """A command whose help names arguments as the usage line does (``SCENARIO``, not
    ``{scenario}`` or ``scenario <path>``); options keep their metavar (``--out DIR``)."""

    @staticmethod
    def _arg_name(param: TyperArgument) -> str:
        return param.metavar or param.name.upper()

    def collect_usage_pieces(self, ctx) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if isinstance(param, TyperArgument):
                name = self._arg_name(param)
                pieces.append(name if param.required else f"[{name}]")
            else:
                pieces.extend(param.get_usage_pieces(ctx))
        return pieces

    def format_options(self, ctx, formatter) -> None:
        args, opts = [], []
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is None:
                continue
            if isinstance(param.show_default, str):  # typer writes "[default: (text)]"
                record = (record[0], record[1].replace(f"default: ({param.show_default})",
                                                       f"default: {param.show_default}"))
            if isinstance(param, TyperArgument):
                args.append((self._arg_name(param), record[1]))
            else:
                opts.append(record)
        for title, records in (("Arguments", args), ("Options", opts)):
            if records:
                with formatter.section(title):
                    formatter.write_dl(records)


def _command(**kw):
    return app.command(cls=_Command, **kw)

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=EXIT_BAD_INPUT)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"tmem {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="Print the version (tmem <version>) and exit.")] = False,
) -> None:
    """tmem: moving-element train-track simulator for hanging sleepers.

    Every command writes into --out, by default out/<scenario stem>/<command>; "tmem
    COMMAND -h" shows its options. Exit codes: 0 done, 1 a verify check failed, 2 bad input
    (nothing written), 3 diverged, 130 interrupted.
    """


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


# Rerun recording options (tmem.io.recording), shared by the commands that record.
RerunFile = Annotated[Optional[Path], typer.Option(
    "--rerun", metavar="FILE.rrd",
    help="Also write a Rerun recording (.rrd): time series and 3-D track geometry.")]
RerunEvery = Annotated[Optional[int], typer.Option(
    "--rerun-every", min=1, metavar="N", show_default="at most 1000 frames",
    help="One 3-D frame per N recorded steps (the plots keep every step).")]
Spawn = Annotated[bool, typer.Option(
    "--spawn", help="Open the Rerun viewer on the recording too (needs a display).")]
Overwrite = Annotated[bool, typer.Option(
    "--overwrite", help="Replace this command's previous outputs in --out (other files in "
    "it are never touched; without it a non-empty --out is refused).")]
DryRun = Annotated[bool, typer.Option(
    "--dry-run", help="Validate the scenario and --out, print the steps and memory the run "
    "needs, and stop (writes nothing).")]
def _scenario_argument(help: str):
    return Annotated[Path, typer.Argument(metavar="SCENARIO", help=help)]


def _json_option(what: str):
    return Annotated[bool, typer.Option(
        "--json", help=f"Print the {what} as JSON on stdout (only that).")]


Sets = Annotated[Optional[list[str]], typer.Option(
    "--set", metavar="KEY=VALUE",
    help="Override a scenario key, dotted.key=value (value read as TOML), repeatable.")]
# Dask scale-out of a checkpointed campaign (tmem.campaign.DaskExecutor)
Scheduler = Annotated[Optional[str], typer.Option(
    "--scheduler", metavar="ADDRESS", show_default="none: batches run in this process",
    help="Run the batches on the Dask distributed scheduler at this "
    "address (e.g. tcp://10.0.0.5:8786); needs the dask extra (pip install '.[dask]' in a "
    "tmem checkout). See docs/cluster.md.")]
LocalWorkers = Annotated[Optional[int], typer.Option(
    "--local-workers", min=1, metavar="N",
    help="Run the batches on a local Dask cluster of N worker processes (one thread "
    "each; TMEM_THREADS = cores / N unless set); needs the dask extra (pip install "
    "'.[dask]' in a tmem checkout).")]
OUT_ROOT = Path("out")  # --out defaults to OUT_ROOT / <scenario stem> / <command>


def _out_option(command: str, default: str | None = None):
    """The --out option of ``command``: one rule on every command that writes files
    (``default``: how the default is said, if not ``out/<scenario stem>/<command>``)."""
    return Annotated[Optional[Path], typer.Option(
        "--out", "-o", metavar="DIR", show_default=default or f"out/<scenario stem>/{command}",
        help="Output directory: missing or empty (or this command's outputs, with "
             "--overwrite).")]


def _out_dir(out: Path | None, scenario: Path, command: str) -> Path:
    """--out, or its default ``out/<scenario stem>/<command>`` (said on stderr)."""
    if out is not None:
        return out
    out = OUT_ROOT / Path(scenario).stem / command
    typer.echo(f"note: --out {out}", err=True)
    return out


def _check_out(out: Path, kind: str, overwrite: bool, resume: bool = False) -> None:
    from .io.outdir import OutDirError, check_out_dir

    try:
        check_out_dir(out, kind, overwrite=overwrite, resume=resume)
    except OutDirError as exc:
        raise _fail(str(exc)) from None


@contextlib.contextmanager
def _locked(out: Path, kind: str | None = None):
    """Hold --out's lock while the block writes; ``kind``: remove its previous outputs
    first (--overwrite)."""
    from .io.outdir import OutDirError, OutDirLock, remove_outputs

    try:
        lock = OutDirLock(out).__enter__()
    except OutDirError as exc:
        raise _fail(str(exc)) from None
    try:
        for tmp in lock.stale:
            typer.echo(f"note: removed {tmp}, left by an interrupted tmem", err=True)
        if kind is not None:
            remove_outputs(out, kind)
        yield lock
    finally:
        lock.__exit__(None, None, None)


def _print_needs(model) -> None:
    from .budget import estimate, format_bytes

    needs = estimate(model)
    typer.echo(f"valid: {needs.steps} time steps, {needs.rows} recorded rows, "
               f"about {format_bytes(needs.memory_bytes)} of memory")


def _check_rerun(path: Path | None) -> None:
    """Refuse a recording that could not be written, before any simulation (exit 2)."""
    if path is None:
        return
    from .io.recording import RecordingError, check_enabled

    if path.suffix != ".rrd":
        typer.echo(f"error: --rerun: expected a .rrd file name, got {path}", err=True)
        raise typer.Exit(code=2)
    try:
        check_enabled()
    except RecordingError as exc:
        typer.echo(f"error: --rerun: {exc}", err=True)
        raise typer.Exit(code=2) from None


def _recorded(path: Path, spawn: bool) -> None:
    from .io.recording import spawn_note

    typer.echo(f"recording          {path} ({path.stat().st_size / 1e6:.1f} MB)", err=True)
    note = spawn_note(spawn)
    if note:
        typer.echo(f"note: --spawn: {note}", err=True)


@_command()
def run(
    scenario: _scenario_argument(
        "Scenario TOML file (see scenarios/; tmem init NAME writes one)."),
    out: _out_option("run") = None,
    set_: Sets = None,
    json_out: _json_option("summary") = False,
    rerun_file: RerunFile = None,
    rerun_every: RerunEvery = None,
    spawn: Spawn = False,
    overwrite: Overwrite = False,
    dry_run: DryRun = False,
) -> None:
    """Run one deterministic case; write timeseries.parquet and summary.json into --out.

    summary.json has the DAF (max contact force / static wheel load) overall and per wheel
    (wheel 1 = front) and where the largest contact force occurred (wheel, x [m], t [s]).
    --set changes any scenario key for this run, e.g. --set speed_kmh=300 (the speed
    [km/h]). Exits 3 if the solution diverged (summary.json then has null results and the
    reason)."""
    from . import api

    try:
        model = api.load(scenario, sets=set_ or ())
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    out = _out_dir(out, scenario, "run")
    _check_rerun(rerun_file)
    _check_out(out, "run", overwrite)
    if dry_run:
        _print_needs(model)
        return
    summary = _run_and_write(model, out, overwrite, json_out, rerun_file, rerun_every, spawn)
    if summary["diverged"]:
        typer.echo(f"error: the solution diverged: {summary['diverged_reason']}; no results "
                   "(a smaller numerics.dt_s may help)", err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _run_and_write(model, out, overwrite, json_out, rerun_file, rerun_every, spawn) -> dict:
    """tmem.run, Result.write (and tmem.record); print the summary."""
    from . import api
    from .io.outdir import OutDirError

    # a recording draws the engine's frames: one per 3-D frame (--rerun-every, else as many
    # as tmem.io.recording.frame_every_for allows)
    frame_every = rerun_every if rerun_file is not None else None
    with (_stdout_to_stderr() if json_out else contextlib.nullcontext()):
        result = api.run(model, frame_every=frame_every, frames=rerun_file is not None)
        try:
            summary = result.write(out, overwrite=overwrite)
        except OutDirError as exc:
            raise _fail(str(exc)) from None
        if rerun_file is not None:
            api.record(result, rerun_file, every=rerun_every, spawn=spawn)
    if json_out:
        typer.echo(json.dumps(summary, allow_nan=False))
    else:
        _print_summary(model.name, result.resolved, summary, out)
    if rerun_file is not None:
        _recorded(rerun_file, spawn)
    return summary


def _print_summary(name: str, resolved: dict, summary: dict, out: Path) -> None:
    static = summary["static_wheel_load_N"]
    per_wheel = ", ".join(_fmt(d) for d in summary["daf_per_wheel"])
    typer.echo(f"scenario           {name} at {resolved['speed_kmh']:.1f} km/h")
    typer.echo(f"static wheel load  {_fmt_force(static)}")
    typer.echo(f"max contact force  {_fmt_force(summary['max_contact_force_N'])}")
    typer.echo(f"DAF                {_fmt(summary['daf'])} (per wheel: {per_wheel})")
    lost = summary["contact_lost"]
    typer.echo(f"contact lost       {'n/a' if lost is None else 'yes' if lost else 'no'}")
    typer.echo(f"written            {out / 'timeseries.parquet'}, {out / 'summary.json'}")


def _bundled(name: str) -> Path:
    """A scenario shipped with tmem (installed as package data, or in a source checkout)."""
    from .scenario import bundled_path

    return bundled_path(name)


@_command()
def montecarlo(
    scenario: Annotated[Optional[Path], typer.Argument(
        metavar="SCENARIO", show_default="the bundled montecarlo_default.toml",
        help="Monte Carlo scenario TOML (a scenario with a [montecarlo] table).")] = None,
    samples: Annotated[Optional[int], typer.Option(
        "--samples", metavar="N", show_default="montecarlo.samples of the scenario; "
        "bundled: 1000", help="Number of samples.")] = None,
    seed: Annotated[Optional[int], typer.Option(
        "--seed", metavar="N", show_default="montecarlo.seed of the scenario; "
        "bundled: 20261212", help="Root random seed (a sample depends only on it and its "
        "id).")] = None,
    batch_size: Annotated[Optional[int], typer.Option(
        "--batch-size", metavar="N", show_default="montecarlo.batch_size of the "
        "scenario; bundled: 256", help="Samples per kernel batch and checkpoint file.")] = None,
    batch_old: Annotated[Optional[int], typer.Option(
        "--batch", hidden=True, help="The earlier name of --batch-size.")] = None,
    paired: Annotated[bool, typer.Option(
        "--paired", help="Run each sample also without its voids (same speed and rail "
        "profile) and report the void-induced amplification (largest force with voids / "
        "without, near the voids and over the passage); doubles the run time "
        "(montecarlo.paired).")] = False,
    out: _out_option("montecarlo") = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Complete an interrupted run in --out (finished batches are kept): "
        "the scenario, --samples, --seed and --batch-size come from its run.json.")] = False,
    set_: Sets = None,
    json_out: _json_option("summary") = False,
    rerun_file: RerunFile = None,
    rerun_samples: Annotated[int, typer.Option(
        "--rerun-samples", min=1, metavar="N", help="With --rerun: how many of the most "
        "severe samples (largest DAF) to re-run and record.")] = 3,
    rerun_every: RerunEvery = None,
    spawn: Spawn = False,
    scheduler: Scheduler = None,
    local_workers: LocalWorkers = None,
    overwrite: Overwrite = False,
    dry_run: DryRun = False,
) -> None:
    """DAF statistics over random void patterns and speeds (the main job).

    Writes samples.parquet (one row per sample: speed [km/h], voids, forces [N], DAF, the
    wheel with the largest force), summary.json and PNG plots into --out; prints a
    readable summary. Interrupt with Ctrl-C and complete later with --resume.
    With --rerun, the most severe samples are re-run with recording on and written, with
    the DAF distribution of all samples, to a Rerun recording. With --scheduler or
    --local-workers the batches run as Dask tasks, with the same samples and resume.
    Exits 3 if every sample diverged, 130 if interrupted.
    """
    from . import api
    from .campaign import CampaignError, ExecutorError, prepare

    _exclusive(resume, overwrite, scheduler, local_workers)
    if batch_old is not None:  # the earlier name: old command lines keep working
        if batch_size is not None and batch_size != batch_old:
            raise _fail(f"--batch {batch_old} and --batch-size {batch_size} differ (--batch is "
                        "the earlier name of --batch-size: give one)")
        batch_size = batch_old

    bundled = _bundled("montecarlo_default.toml")
    out = _out_dir(out, scenario or bundled, "montecarlo")
    # --paired is the scenario key montecarlo.paired (part of the run's identity: resume)
    given = list(set_ or ()) + (["montecarlo.paired=true"] if paired else [])
    _check_rerun(rerun_file)
    flags = dict(samples=samples, seed=seed, batch_size=batch_size)
    if dry_run:
        sets = given + [f"montecarlo.{k}={v}" for k, v in flags.items() if v is not None]
        try:
            _, spec, _, _ = prepare(scenario or (None if resume else bundled), sets, out,
                                    resume, overwrite)
        except (ScenarioError, CampaignError) as exc:
            raise _fail(str(exc)) from None
        typer.echo(f"valid: {spec.samples} samples in {-(-spec.samples // spec.batch_size)} "
                   f"batches of {spec.batch_size}")
        return

    interrupted = False
    with (_stdout_to_stderr() if json_out else contextlib.nullcontext()):
        bar, progress = (contextlib.nullcontext(), None) if json_out else _progress_bar()
        try:
            with bar:
                mc = api.montecarlo(scenario, **flags, out=out, overwrite=overwrite,
                                    resume=resume, scheduler=scheduler,
                                    local_workers=local_workers, progress=progress,
                                    report=lambda m: typer.echo(m, err=True),
                                    sets=given)
        except (ScenarioError, CampaignError, ExecutorError) as exc:
            raise _fail(str(exc)) from None
        except api.Interrupted as exc:
            interrupted, mc = True, exc.result
        except KeyboardInterrupt:
            typer.echo(f"interrupted: the finished batches are kept; complete the run with "
                       f"--resume --out {out}", err=True)
            raise typer.Exit(code=EXIT_INTERRUPTED) from None
        summary = mc.summary
        recorded = None
        if rerun_file is not None and not interrupted and summary.get("n"):
            from .campaign import record_worst_samples

            typer.echo(f"recording the {rerun_samples} most severe sample(s) ...", err=True)
            _, recorded = record_worst_samples(out, mc.base, mc.spec, rerun_file, rerun_samples,
                                               every=rerun_every, spawn=spawn)
    _report_montecarlo(mc, out, json_out, interrupted)
    if recorded is not None:
        typer.echo(f"recorded samples   {recorded} (largest DAF first)", err=True)
        _recorded(rerun_file, spawn)
    if interrupted:
        raise typer.Exit(code=EXIT_INTERRUPTED)
    if summary.get("n") is None and summary["complete"] and summary.get("diverged"):
        typer.echo(f"error: every one of the {mc.spec.samples} samples diverged: no statistics "
                   "(a smaller numerics.dt_s may help)", err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _report_montecarlo(mc, out: Path, json_out: bool, interrupted: bool) -> None:
    """Print a Monte Carlo run's summary (stdout) and its warnings (stderr)."""
    summary = mc.summary
    if json_out:
        typer.echo(json.dumps(summary, allow_nan=False))
    else:
        from .stats import format_summary

        if summary.get("n"):
            typer.echo(format_summary(summary))
        amp = summary.get("amplification")
        if amp:
            for part in ("local", "global"):
                a = amp[part]
                if a.get("n"):
                    typer.echo(f"amplification {part:<6} median {a['p50']:.3f}  P95 {a['p95']:.3f}"
                               f"  max {a['max']:.3f}  (voids / no voids, n = {a['n']})")
        typer.echo(f"written            {out / 'samples.parquet'}, {out / 'summary.json'}, plots")
    if summary.get("diverged"):
        typer.echo(f"warning: {summary['diverged']} sample(s) diverged and were excluded: "
                   f"ids {summary['diverged_sample_ids'][:10]}", err=True)
    if interrupted:
        typer.echo(f"interrupted: {summary['samples_done']} of {mc.spec.samples} samples done; "
                   f"complete the run with --resume --out {out}", err=True)


def _exclusive(resume: bool, overwrite: bool, scheduler, local_workers) -> None:
    """Refuse the options of a checkpointed campaign that exclude each other (exit 2)."""
    if scheduler is not None and local_workers is not None:
        raise _fail("--scheduler and --local-workers exclude each other")
    if resume and overwrite:
        raise _fail("--resume and --overwrite exclude each other")


class _LazyProgress:
    """A rich Progress used as a context manager that shows itself at its first update: a
    command refused before its run starts (a validation error) prints no empty bar."""

    def __init__(self, prog):
        self.prog, self.started = prog, False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        if self.started:
            self.prog.stop()
        return False

    def show(self) -> None:
        if not self.started:
            self.started = True
            self.prog.start()


def _progress_bar(what: str = "samples"):
    """A rich progress bar on stderr: ``what`` done, per second, ETA (the total comes with
    the first update, and the bar with it)."""
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    prog = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"),
                    TimeRemainingColumn(), console=Console(stderr=True), transient=False)
    task = prog.add_task("montecarlo", total=None, rate="")
    bar = _LazyProgress(prog)
    t0 = [None, 0]

    def update(done: int, total_: int) -> None:
        bar.show()
        now = time.perf_counter()
        if t0[0] is None:
            t0[0], t0[1] = now, done
        rate = (done - t0[1]) / (now - t0[0]) if now > t0[0] and done > t0[1] else 0.0
        prog.update(task, completed=done, total=total_,
                    rate=f"{rate:.1f} {what}/s" if rate else "")

    return bar, update


@_command()
def sweep(
    scenario: _scenario_argument(
        "Base scenario TOML (its voids and speed are replaced per grid point), e.g. "
        "scenarios/paper_4_2_case1.toml."),
    out: _out_option("sweep") = None,
    cases: Annotated[str, typer.Option(
        "--cases", metavar="LIST",
        help='Section 4.2 cases: "1-9", "1,2,4", "1-3,7". Case 1 = one hanging '
             "sleeper; case k >= 2 = two, with k - 1 supported between.")] = "1-9",
    speeds_kmh: Annotated[str, typer.Option(
        "--speeds-kmh", metavar="RANGE",
        help='Speeds [km/h]: start:stop:step (stop included) or a list, '
             '"200:400:20", "320", "250,320".')] = "200:400:20",
    figure_speed_kmh: Annotated[Optional[float], typer.Option(
        "--figure-speed-kmh", metavar="KMH", show_default="the grid speed nearest 320",
        help="Speed [km/h] of the contact-force figure (a grid speed).")] = None,
    set_: Sets = None,
    json_out: _json_option("table") = False,
    rerun_file: RerunFile = None,
    rerun_every: RerunEvery = None,
    spawn: Spawn = False,
    overwrite: Overwrite = False,
) -> None:
    """Pattern x speed grid of the paper's section 4.2 cases, run as one batched ensemble.

    Writes sweep.csv and sweep.parquet (one row per case and speed), fig6_contact_force.png
    (cases 1-6 at one speed) and fig7_daf.png (DAF per case for every speed) into --out;
    prints the DAF table (with --json: the rows as JSON).
    With --rerun, the figure's cases are re-run with every step recorded and written, with
    the DAF of every case against the speed, to a Rerun recording. Exits 3 if every
    instance diverged.
    """
    from .paper_cases import GridError, build_grid, parse_cases, parse_speeds, sweep_metadata

    _check_rerun(rerun_file)
    try:
        grid_cases, speeds = parse_cases(cases), parse_speeds(speeds_kmh)
        points = build_grid(scenario, grid_cases, speeds, set_ or (), figure_speed_kmh)
        _, base = load_scenario(scenario, set_ or ())
    except (GridError, ScenarioError) as exc:
        raise _fail(str(exc)) from None
    out = _out_dir(out, scenario, "sweep")
    _check_out(out, "sweep", overwrite)
    meta = sweep_metadata(base, points)
    with _locked(out, "sweep" if overwrite else None):
        with (_stdout_to_stderr() if json_out else contextlib.nullcontext()):
            rows = _sweep(out, grid_cases, speeds, points, meta, json_out, rerun_file,
                          rerun_every, spawn)
        if json_out:
            from .paper_cases import sweep_json

            typer.echo(json.dumps(sweep_json(rows, meta), allow_nan=False))
    if rows and all(r.diverged for r in rows):
        typer.echo("error: every instance diverged: no results", err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _sweep(out, grid_cases, speeds, points, meta, json_out, rerun_file, rerun_every, spawn):
    """The body of ``tmem sweep`` once everything is validated and --out is locked (with
    ``json_out``, stdout is stderr here: the caller prints the JSON)."""
    from .paper_cases import run_sweep, write_outputs

    typer.echo(f"sweep: {len(grid_cases)} cases x {len(speeds)} speeds = {len(points)} "
               "instances in one batch", err=True)
    bar, progress = _steps_progress_bar()
    with bar:
        results = run_sweep(points, progress)
    rows, files = write_outputs(out, points, results, meta)
    if not json_out:
        _print_sweep_table(rows)
    typer.echo(f"written            {', '.join(str(f) for f in files)}")
    bad = [(r.case, r.speed_kmh) for r in rows if r.diverged]
    if bad:
        typer.echo(f"warning: {len(bad)} instance(s) diverged (NaN in sweep.csv): "
                   f"(case, km/h) {bad[:10]}", err=True)
    if rerun_file is not None:
        from .paper_cases import record_sweep

        typer.echo("recording the figure's cases ...", err=True)
        _, chosen = record_sweep(points, rows, rerun_file, every=rerun_every, spawn=spawn)
        typer.echo("recorded           "
                   + ", ".join(f"case {p.case} at {p.speed_kmh:g} km/h" for p in chosen), err=True)
        _recorded(rerun_file, spawn)
    return rows


def _steps_progress_bar():
    """A rich progress bar on stderr over instance-steps (what ``run_batch`` reports)."""
    from rich.console import Console
    from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    prog = Progress(TextColumn("instance-steps"), BarColumn(),
                    TextColumn("{task.percentage:>3.0f} %"), TimeElapsedColumn(),
                    TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True))
    task = prog.add_task("sweep", total=None)
    bar = _LazyProgress(prog)

    def update(done: int, total: int) -> None:
        bar.show()
        prog.update(task, completed=done, total=total)

    return bar, update


def _print_sweep_table(rows) -> None:
    import numpy as np

    from .paper_cases import daf_table

    cases, speeds, daf = daf_table(rows)
    typer.echo("DAF = max contact force / static wheel load"
               f" ({rows[0].static_wheel_load_N / 1e3:.2f} kN)" if rows else "")
    typer.echo("speed_kmh " + " ".join(f"{'case ' + str(c):>8}" for c in cases)
               + "   lowest  highest")
    for i, v in enumerate(speeds):
        row = daf[i]
        ok = np.isfinite(row)
        low = cases[int(np.nanargmin(row))] if ok.any() else "-"
        high = cases[int(np.nanargmax(row))] if ok.any() else "-"
        typer.echo(f"{v:9g} " + " ".join(f"{d:8.4f}" for d in row) + f"   {low!s:>6}  {high!s:>7}")


@_command()
def sensitivity(
    source: Annotated[Path, typer.Argument(
        metavar="SOURCE", help="The folder of a finished tmem montecarlo run (given data: no "
        "new simulations), or a scenario TOML with a [sensitivity] table (a Sobol design, "
        "e.g. scenarios/sensitivity_track.toml).")],
    sobol: Annotated[Optional[int], typer.Option(
        "--sobol", metavar="N", show_default="sensitivity.samples of the scenario",
        help="N of the Sobol design: a power of 2; it runs N (d + 2) passages for d "
        "inputs.")] = None,
    out: _out_option("sensitivity") = None,
    resamples: Annotated[Optional[int], typer.Option(
        "--resamples", min=10, metavar="R", show_default="100 (a design: its table's)",
        help="Bootstrap resamples of the confidence intervals.")] = None,
    seed: Annotated[int, typer.Option(
        "--seed", metavar="N", help="Given data: seed of the bootstrap and of the noise "
        "input (a design draws both from sensitivity.seed).")] = 0,
    batch_size: Annotated[Optional[int], typer.Option(
        "--batch-size", metavar="N", show_default="sensitivity.batch_size; 256",
        help="Design runs per kernel batch and checkpoint file.")] = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Complete an interrupted design in --out (finished batches are "
        "kept); give the same scenario and options.")] = False,
    set_: Sets = None,
    json_out: _json_option("sensitivity.json") = False,
    scheduler: Scheduler = None,
    local_workers: LocalWorkers = None,
    overwrite: Overwrite = False,
) -> None:
    """Which uncertain input drives the DAF: sensitivity indices with confidence intervals.

    From a Monte Carlo run (given data): the delta moment-independent measure, its
    first-order Sobol estimate and the RBD-FAST first-order index of the DAF (and of the
    largest force, and of the void-induced amplification of paired runs) for every
    sampled input (speed, void count, largest cluster, largest and mean gap [mm], mean
    loss, fully unsupported sleepers, tensionless ballast); a noise input shows the
    estimators' floor. From a scenario with a [sensitivity] table: a Saltelli design of
    its inputs (any numeric scenario keys with distributions), run as checkpointed
    batches (--resume, Dask), and first-order and total Sobol indices. Writes
    sensitivity.json, sensitivity.csv and sensitivity.png into --out; prints a ranked
    table. Exits 2 for bad input or nothing to analyse, 3 if no index could be computed
    (diverged design runs), 130 if interrupted."""
    from . import api
    from .campaign import CampaignError, ExecutorError
    from .gsa import SensitivityError
    from .io.outdir import OutDirError

    given = source.is_dir()
    if given:
        for flag, value in (("--sobol", sobol), ("--batch-size", batch_size),
                            ("--set", set_), ("--scheduler", scheduler),
                            ("--local-workers", local_workers)):
            if value:
                raise _fail(f"{flag} needs a scenario with a [sensitivity] table; {source} "
                            "is the folder of a Monte Carlo run (given data)")
        if resume:
            raise _fail("--resume completes a Sobol design; a given-data analysis has nothing "
                        "to resume")
    _exclusive(resume, overwrite, scheduler, local_workers)
    out = _out_dir(out, _sensitivity_stem(source) if given else source, "sensitivity")
    with (_stdout_to_stderr() if json_out else contextlib.nullcontext()):
        bar, progress = (contextlib.nullcontext(), None) if json_out else \
            _progress_bar("inputs" if given else "runs")
        try:
            with bar:
                result = api.sensitivity(
                    source, sobol=sobol, out=out, resamples=resamples, seed=seed,
                    batch_size=batch_size, overwrite=overwrite, resume=resume,
                    scheduler=scheduler, local_workers=local_workers, progress=progress,
                    report=lambda m: typer.echo(m, err=True), sets=set_ or ())
        except (ScenarioError, CampaignError, ExecutorError, SensitivityError,
                OutDirError) as exc:
            raise _fail(str(exc)) from None
        except KeyboardInterrupt:
            typer.echo(f"interrupted: the finished batches are kept; complete the design with "
                       f"--resume --out {out}", err=True)
            raise typer.Exit(code=EXIT_INTERRUPTED) from None
    if json_out:
        typer.echo(json.dumps(result.summary, allow_nan=False))
    else:
        from .gsa import format_summary

        typer.echo(format_summary(result.summary))
        typer.echo(f"written            {out / 'sensitivity.json'}, {out / 'sensitivity.csv'}, "
                   f"{out / 'sensitivity.png'}")
    if not result.summary["indices"]:
        typer.echo("error: no sensitivity index could be computed: "
                   + "; ".join(result.summary["notes"]), err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _sensitivity_stem(run_dir: Path) -> Path:
    """The scenario name of a Monte Carlo folder (its summary.json), for --out's default;
    else the folder's name."""
    try:
        name = json.loads((run_dir / "summary.json").read_text())["tmem"]["scenario"]["name"]
        return Path(str(name))
    except (OSError, ValueError, KeyError, TypeError):
        return run_dir


@_command()
def limits(
    survey: Annotated[Optional[Path], typer.Argument(
        metavar="SURVEY", show_default="none; needed unless --map",
        help="The voided sleepers as an inspection reports them: CSV with a header line "
             "(sleeper or chainage_m [m], gap_mm [mm], loss [-] optional, default 0) or "
             "TOML [[voids]] tables with those keys.")] = None,
    scenario: Annotated[Optional[Path], typer.Option(
        "--scenario", metavar="SCENARIO", show_default="the bundled paper_4_2_case1.toml",
        help="Base scenario: track, vehicle, contact and numerics (its voids and speed are "
             "replaced).")] = None,
    daf_max: Annotated[Optional[float], typer.Option(
        "--daf-max", metavar="DAF", show_default="none",
        help="Criterion: DAF (max contact force / static wheel load) at most this.")] = None,
    force_max_kn: Annotated[Optional[float], typer.Option(
        "--force-max-kN", metavar="KN", show_default="none",
        help="Criterion: max contact force [kN] at most this (with --daf-max: both).")] = None,
    speeds_kmh: Annotated[Optional[str], typer.Option(
        "--speeds-kmh", metavar="RANGE", show_default="80:350:5; with --map 100:395:5",
        help="Speeds [km/h] scanned in one batch: start:stop:step (stop included) or a "
             "list.")] = None,
    tol_kmh: Annotated[Optional[float], typer.Option(
        "--tol-kmh", metavar="KMH", show_default="1",
        help="Each crossing of the criterion is refined to this width [km/h].")] = None,
    interaction_m: Annotated[Optional[float], typer.Option(
        "--interaction-m", metavar="M", show_default="12 (docs/limits.md)",
        help="Voids at most this far apart [m] interact and are simulated together.")] = None,
    quantile: Annotated[Optional[float], typer.Option(
        "--quantile", metavar="Q", show_default="none",
        help="With a random rail profile in the scenario ([irregularity] kind = \"psd\"): "
             "the criterion is on this quantile (e.g. 0.95) of the DAF and force over "
             "--realisations profiles at each speed, with its confidence interval.")] = None,
    realisations: Annotated[Optional[int], typer.Option(
        "--realisations", metavar="R", show_default="20",
        help="--quantile: rail profiles per speed (the same at every speed).")] = None,
    map_: Annotated[bool, typer.Option(
        "--map", help="Instead of a survey: the DAF over gap x speed of a void shape, with "
             "the criterion's contour (limits_map.csv, limits_map.png).")] = False,
    shape: Annotated[Optional[str], typer.Option(
        "--shape", metavar="SHAPE", show_default="3",
        help="--map: the void shape, a count of consecutive sleepers (3) or sleeper offsets "
             "(0,2,3).")] = None,
    gaps_mm: Annotated[Optional[str], typer.Option(
        "--gaps-mm", metavar="RANGE", show_default="0:2.9:0.1",
        help="--map: gaps [mm] under every sleeper of the shape.")] = None,
    loss: Annotated[Optional[float], typer.Option(
        "--loss", metavar="LOSS", show_default="0",
        help="--map: support loss [-] once the gap has closed (1: never supported).")] = None,
    out: _out_option("limits", "out/<survey stem>/limits; with --map "
                     "out/<scenario stem>/limits_map") = None,
    set_: Sets = None,
    json_out: _json_option("results") = False,
    overwrite: Overwrite = False,
) -> None:
    """The speed restriction that surveyed voids need, or (--map) the safe map of gap
    against speed.

    The voids are grouped into clusters that interact (--interaction-m); for each cluster the
    DAF is computed over --speeds-kmh in one batched ensemble, every crossing of the criterion
    is refined in batched rounds to --tol-kmh, and the permissible speed is the highest
    speed up to which the criterion holds at every speed below it. Writes limits.csv,
    limits_curves.csv, limits.json and limits_cluster_<k>.png into --out (default
    out/<survey stem>/limits; with --map: limits_map.csv, limits_map.png, limits.json,
    default out/<scenario stem>/limits_map) and prints the table. Exits 3 if every
    instance diverged.
    """
    from .api import LIMITS_BASE, _scenario_path
    from .api import limits as api_limits
    from .io.outdir import OutDirError
    from .paper_cases import GridError

    try:
        path = _scenario_path(LIMITS_BASE if scenario is None else scenario)
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    if out is None and (map_ or survey is not None):
        out = _out_dir(None, path if map_ else survey, "limits_map" if map_ else "limits")
    reporter = (lambda line: typer.echo(f"limits: {line}", err=True))
    bar, progress = _steps_progress_bar()
    try:
        with (_stdout_to_stderr() if json_out else contextlib.nullcontext()), bar:
            result = api_limits(survey, path, daf_max=daf_max, force_max_kN=force_max_kn,
                                map=map_, speeds_kmh=speeds_kmh, tol_kmh=tol_kmh,
                                interaction_m=interaction_m, shape=shape, gaps_mm=gaps_mm,
                                loss=loss, quantile=quantile, realisations=realisations,
                                out=out, overwrite=overwrite, sets=set_ or (),
                                progress=progress, report=reporter)
    except (ScenarioError, GridError, OutDirError) as exc:
        raise _fail(str(exc)) from None
    if json_out:
        typer.echo(json.dumps(result.to_json(), allow_nan=False))
    elif map_:
        _print_map(result)
    else:
        _print_limits(result)
    typer.echo(f"written            {', '.join(str(f) for f in result.files)}",
               err=json_out)
    n_bad = int(result.diverged.sum()) if map_ else sum(
        s.diverged for c in result.curves.values() for s in c)
    n_all = result.study.n_instances if map_ else sum(len(c) for c in result.curves.values())
    if n_bad:
        typer.echo(f"warning: {n_bad} of {n_all} instance(s) diverged (counted as failing the "
                   "criterion; a smaller numerics.dt_s may help)", err=True)
    if n_bad == n_all:
        typer.echo("error: every instance diverged: no results", err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _print_limits(result) -> None:
    from .speed_limits import CONFIDENCE

    rows = result.rows()
    first = next(iter(result.curves.values()))[0]
    static = first.static_wheel_load_N
    typer.echo(f"criterion          {result.study.criterion.describe(static)} (static wheel load "
               f"{static / 1e3:.2f} kN)")
    typer.echo(f"speeds             {min(result.study.speeds_kmh):g}-"
               f"{max(result.study.speeds_kmh):g} km/h, crossings refined to "
               f"{result.study.tol_kmh:g} km/h; clusters: voids at most "
               f"{result.study.interaction_m:g} m apart")
    q = result.study.quantile
    if q is not None:
        typer.echo(f"quantile           the criterion is on the {q:g}-quantile over "
                   f"{result.study.realisations} rail profiles per speed (DAF and force); "
                   f"{CONFIDENCE * 100:g} % order-statistic intervals")
    head = (f"{'cluster':>7}  {'sleepers':<14} {'gaps [mm]':<16} {'permissible':>11}  "
            f"{'exceeds at':>10}  {'DAF there':>9}  {'wheel':>5}  {'peak x [m]':>10}")
    typer.echo(head)
    typer.echo(f"{'':>7}  {'':<14} {'':<16} {'[km/h]':>11}  {'[km/h]':>10}")
    for c, r in zip(result.study.clusters, rows):
        sl = c.short()
        gaps = ", ".join(f"{g:g}" for g in r["gaps_mm"])
        if len(gaps) > 16:
            gaps = gaps[:13] + "..."
        perm = r["permissible_speed_kmh"]
        typer.echo(f"{r['cluster']:>7}  {sl:<14} {gaps:<16} "
                   f"{'below range' if perm is None else format(perm, 'g'):>11}  "
                   f"{_fmt(r['first_exceedance_kmh'], 'g') if r['first_exceedance_kmh'] is not None else 'none':>10}  "
                   f"{_fmt(r['daf_at_permissible'], '.4f'):>9}  "
                   f"{_fmt(r['governing_wheel'], 'd'):>5}  {_fmt(r['peak_position_m'], '.2f'):>10}")
    if q is not None:
        from .stats import quantile_ci_min_samples

        need = quantile_ci_min_samples(q, CONFIDENCE)
        for r in rows:
            lo, hi = r["daf_ci_lo_at_permissible"], r["daf_ci_hi_at_permissible"]
            if r["permissible_speed_kmh"] is None:
                continue
            ci = f"[{_ci_bound(lo)}, {_ci_bound(hi)}]"
            typer.echo(f"quantile CI        cluster {r['cluster']}: DAF {q:g}-quantile "
                       f"{_fmt(r['daf_at_permissible'], '.4f')} at "
                       f"{r['permissible_speed_kmh']:g} km/h, CI {ci}"
                       + (f" (n/a: a two-sided interval needs >= {need} realisations)"
                          if result.study.realisations < need else ""))
    for c in result.study.clusters:
        lim = result.limits[c.index]
        if lim.status != "limited":
            typer.echo(f"note: cluster {c.index}: {lim.text}")
        if len(lim.unsafe_bands_kmh) > 1:
            typer.echo(f"note: cluster {c.index}: the criterion fails at "
                       + ", ".join(f"{lo:g}-{hi:g}" for lo, hi in lim.unsafe_bands_kmh)
                       + " km/h and holds between")


def _ci_bound(x) -> str:
    import math

    return "n/a" if x is None or not math.isfinite(x) else f"{x:.4f}"


def _print_map(result) -> None:
    import numpy as np

    s = result.study
    holds = result.holds
    typer.echo(f"criterion          {s.criterion.describe(result.static_wheel_load_N)} (static "
               f"wheel load {result.static_wheel_load_N / 1e3:.2f} kN)")
    typer.echo(f"map                {len(s.gaps_mm)} gaps {min(s.gaps_mm):g}-{max(s.gaps_mm):g} mm "
               f"x {len(s.speeds_kmh)} speeds {min(s.speeds_kmh):g}-{max(s.speeds_kmh):g} km/h "
               f"= {s.n_instances} instances in {result.wall_s:.0f} s")
    typer.echo(f"holds              {int(holds.sum())} of {s.n_instances}")
    typer.echo(f"{'gap [mm]':>8}  highest speed up to which the criterion holds [km/h]")
    for i, g in enumerate(s.gaps_mm):
        bad = np.flatnonzero(~holds[i])
        top = ("below range" if bad.size and bad[0] == 0 else
               f"{s.speeds_kmh[bad[0] - 1]:g}" if bad.size else f"{s.speeds_kmh[-1]:g} (top)")
        typer.echo(f"{g:8g}  {top}")


@_command()
def init(
    name: Annotated[str, typer.Argument(
        metavar="NAME", help="Scenario name: writes NAME.toml (a path without .toml; "
        "e.g. my_line or studies/my_line).")],
    force: Annotated[bool, typer.Option(
        "--force", help="Replace NAME.toml if it exists.")] = False,
) -> None:
    """Write a commented scenario template NAME.toml to start a study from.

    It is the bundled section 4.2 case 1 (one hanging sleeper, 10-DOF vehicle, ballasted
    track, 320 km/h) with every key written and its accepted range as a comment, so it
    validates as written: check it with "tmem run NAME.toml --dry-run". An existing file
    is refused (exit 2) unless --force."""
    from .template import write_template

    path = Path(name)
    if path.suffix == ".toml":
        path = path.with_suffix("")
    target = path.with_name(path.name + ".toml")
    if not path.name or path.name.startswith("."):
        raise _fail(f"init: expected a scenario name such as my_line, got {name!r}")
    if target.is_dir():
        raise _fail(f"init: {target} is a directory")
    if not target.parent.is_dir():
        raise _fail(f"init: {target.parent} is not a directory: create it first")
    try:
        write_template(target, path.name, force=force)
    except FileExistsError:
        raise _fail(f"init: {target} exists: choose another name, or replace it with "
                    "--force") from None
    except OSError as exc:
        raise _fail(f"init: cannot write {target}: {exc.strerror or exc}") from None
    typer.echo(f"written            {target}")
    typer.echo(f"next               tmem run {target} --dry-run", err=True)


@_command()
def verify(
    json_out: _json_option("checks") = False,
    rung: Annotated[Optional[list[int]], typer.Option(
        "--rung", metavar="N", show_default="all", help="Run only this rung (1-5), "
        "repeatable.")] = None,
) -> None:
    """Run the verification ladder (docs/model.md, "Verification ladder") and print check,
    measured, expected, tolerance and pass for every check. Exits 1 if any check fails (a few
    minutes)."""
    from .verify import RUNGS, format_table, run_ladder

    chosen = sorted(set(rung or RUNGS))
    unknown = [k for k in chosen if k not in RUNGS]
    if unknown:
        typer.echo(f"error: --rung: no rung {unknown[0]} (rungs are {', '.join(map(str, RUNGS))})",
                   err=True)
        raise typer.Exit(code=2)

    def progress(line: str) -> None:
        typer.echo(line, err=True)

    with _stdout_to_stderr():
        checks = run_ladder(chosen, progress)
    if json_out:
        typer.echo(json.dumps([c.as_dict() for c in checks]))
    else:
        typer.echo(format_table(checks))
    if not all(c.passed for c in checks):
        raise typer.Exit(code=1)


def main() -> None:
    """Console-script entry point (``tmem``)."""
    app()


if __name__ == "__main__":
    main()
