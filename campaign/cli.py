"""The ``flatuav campaign`` command, added by :func:`register` (Dask is imported only when it runs)."""

from __future__ import annotations

from pathlib import Path

from flatuav.commandline import App, Argument, Option

#: This package's subcommands.
COMMANDS = ("campaign",)


def register(app: App, only: str | None = None) -> None:
    """Add this package's subcommands (``only``: just that one) to the ``flatuav`` app.

    Notes
    -----
    ``flatuav campaign SPEC.toml -o DIR [--workers N | --scheduler ADDRESS] [--px4 BUILD]
    [--require-success P]`` flies the spec's runs on Dask (an embedded LocalCluster by default)
    and writes ``DIR/runs.parquet``, ``DIR/runs/run-NNNNNN/`` and ``DIR/report.html``. Exit codes:
    0 every run ended ok or failed, 2 a bad spec (nothing started), 3 runs left in error after
    their retries, 5 ``--require-success`` not met, 130/143 interrupted (the same command
    resumes).
    """
    if only in (None, "campaign"):
        app.command("campaign")(campaign)


def campaign(
    spec: Path = Argument(..., help="Campaign spec (TOML): [campaign] and [vary]."),
    out: Path = Option(..., "-o", "--out", help="Campaign folder (the same command "
                       "resumes into it)."),
    workers: int = Option(0, "--workers", help="Embedded cluster: worker processes "
                          "(0: one per CPU core)."),
    scheduler: str | None = Option(None, "--scheduler", help="Run on an existing Dask "
                                   "scheduler (HOST:PORT or tcp://HOST:PORT) instead."),
    px4: Path | None = Option(None, "--px4", help="PX4 build folder on the workers "
                              "(backend px4; overrides [campaign].px4)."),
    require_success: float | None = Option(
        None, "--require-success", help="Exit 5 when the success rate's lower 95 % bound "
        "(Wilson) is under this fraction (0-1), e.g. 0.9 in CI."),
) -> None:
    """Fly many runs of one task with sampled uncertainty on Dask; one verdict, one report."""
    from flatuav import validate
    from flatuav.cluster import MAX_WORKERS, parse_scheduler_address
    from flatuav.console import stderr_console
    from flatuav.errors import InputError

    validate.integer(workers, "--workers", 0, MAX_WORKERS, "worker processes; 0: one per core")
    if scheduler is not None:
        parse_scheduler_address(scheduler)
        if workers:
            raise InputError("--workers is for the embedded cluster; with --scheduler the "
                             "cluster's own workers run the campaign")
    if require_success is not None:
        validate.in_range(require_success, "--require-success", 0.0, 1.0, "fraction of runs")
    from .runner import CampaignOptions, run_campaign
    from .spec import load_spec

    parsed = load_spec(spec, px4)
    console = stderr_console()
    code = run_campaign(parsed, CampaignOptions(out, workers, scheduler, require_success), console)
    raise SystemExit(code)
