"""The campaign folder: its fingerprint, one folder per committed run (renamed into place once, by
run id), the record of every attempt, and runs.parquet rebuilt from the committed runs.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

from flatuav.errors import InputError

__all__ = ["CampaignStore", "RUN_COLUMNS", "fingerprint", "flown_attempts"]

FORMAT = "flatuav-campaign"
#: The fixed columns of runs.parquet, in order (one column per varied parameter follows ``backend``).
RUN_COLUMNS = ("run", "seed", "status", "attempts", "worker", "backend")
METRIC_COLUMNS = ("sim_s", "wall_s", "tracking_rms_m", "closest_approach_m",
                  "tip_closest_approach_m", "grip_time_distance_m", "lowest_height_m", "grasp")


def flown_attempts(record: dict[str, Any]) -> int:
    """How often a run was flown: its recorded attempts but those that never started (sent to a
    worker that died before it began them); at least 1."""
    return len([a for a in record.get("attempts") or [] if a.get("status") != "not started"]) or 1


def _sha256(path: Path | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fingerprint(spec, task_files: dict[str, Path | None]) -> dict[str, Any]:
    """What makes a campaign's runs what they are: the spec's settings (files by content, not by
    path), the flatuav version and the PX4 build (its ``bin/px4``'s SHA-256)."""
    import flatuav

    settings = spec.settings()
    for key in ("task", "vehicle", "gains", "px4"):
        settings.pop(key, None)
    px4 = None
    if spec.px4 is not None:
        px4 = {"sha256": _sha256(Path(spec.px4) / "bin" / "px4")}
    return {"settings": settings,
            "inputs": {name: _sha256(path) for name, path in task_files.items()},
            "flatuav": flatuav.__version__, "px4_build": px4}


def _flat(doc: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(doc, dict):
        out: dict[str, Any] = {}
        for key, value in doc.items():
            if isinstance(value, dict) and not (set(value) & {"uniform", "normal", "choice"}):
                out.update(_flat(value, f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = value
        return out
    return {prefix.rstrip("."): doc}


def _difference(old: dict[str, Any], new: dict[str, Any]) -> str | None:
    """The first difference between two fingerprints, as a phrase, or None."""
    a, b = _flat(old), _flat(new)
    names = {"settings.": "[campaign].", "settings.vary.": "[vary].", "inputs.": "input file ",
             "flatuav": "the flatuav version", "px4_build.sha256": "the PX4 build (bin/px4)"}
    for key in list(a) + [k for k in b if k not in a]:
        if a.get(key) != b.get(key):
            label = key
            for prefix, text in sorted(names.items(), key=lambda kv: -len(kv[0])):
                if key.startswith(prefix):
                    label = text + key[len(prefix):]
                    break
            if key.startswith("inputs."):
                return f"{label} changed (its content differs)"
            if key not in a:
                return f"{label} was added ({_short(b[key])})"
            if key not in b:
                return f"{label} was removed (was {_short(a[key])})"
            return f"{label} changed: {_short(a[key])} -> {_short(b[key])}"
    return None


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 60 else text[:57] + "..."


class CampaignStore:
    """The output folder of one campaign.

    Layout: ``CAMPAIGN.json`` (fingerprint and runs), ``runs/run-NNNNNN/`` per committed run
    (``RUN.json``, ``SUMMARY.json``, the logs), ``errors/run-NNNNNN/`` per run whose retries all
    ended in an infrastructure error (flown again when the campaign resumes), ``attempts.jsonl``
    (every attempt, one line as it starts and one as it ends), ``runs.parquet``, ``report.html``.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.runs_dir = self.root / "runs"
        self.errors_dir = self.root / "errors"
        self._lock = threading.Lock()
        self.session = f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"

    def check(self, print_: dict[str, Any], runs: int) -> str:
        """Check the folder can take this campaign (writing nothing); returns ``"new"`` or
        ``"resume"``.

        Raises
        ------
        flatuav.errors.InputError
            The folder holds another campaign (naming what changed), fewer runs were asked for
            than it was started with, or it is not a campaign folder.
        """
        from flatuav.outputs import check_output_dir, check_output_file, printable

        check_output_dir(self.root, what="-o", create=False)
        manifest = self.root / "CAMPAIGN.json"
        state = "new"
        if manifest.is_file():
            try:
                old = json.loads(manifest.read_text())
            except (OSError, ValueError) as exc:
                raise InputError(f"-o {printable(self.root)}: CAMPAIGN.json is unreadable ({exc}); "
                                 "use another folder") from None
            if old.get("format") != FORMAT:
                raise InputError(f"-o {printable(self.root)}: CAMPAIGN.json is not a flatuav campaign's")
            change = _difference(old.get("fingerprint", {}), print_)
            if change is not None:
                raise InputError(f"-o {printable(self.root)} holds another campaign: {change}; only "
                                 "a larger [campaign].runs continues it (use another folder)")
            if runs < int(old.get("runs", 0)):
                raise InputError(f"-o {printable(self.root)}: it holds a campaign of "
                                 f"{old['runs']} runs; [campaign].runs = {runs} is fewer (raise it, "
                                 "or use another folder)")
            state = "resume"
        elif self.root.is_dir() and any(self.root.iterdir()):
            raise InputError(f"-o {printable(self.root)} is not empty and holds no campaign "
                             "(CAMPAIGN.json); use a new or empty folder")
        elif not self.root.exists():
            check_output_file(self.root, (), "-o")  # its folder must exist and be writable
        return state

    def open(self, print_: dict[str, Any], runs: int) -> str:
        """Create the folder (or check it holds the same campaign) and write CAMPAIGN.json;
        returns ``"new"`` or ``"resume"`` (see :meth:`check`)."""
        from flatuav.outputs import atomic_output, check_output_dir

        state = self.check(print_, runs)
        check_output_dir(self.root, what="-o")
        manifest = self.root / "CAMPAIGN.json"
        self.runs_dir.mkdir(exist_ok=True)
        with atomic_output(manifest, what="-o") as tmp:
            tmp.write_text(json.dumps({"format": FORMAT, "version": 1, "runs": runs,
                                       "fingerprint": print_}, indent=1))
        return state

    def run_dir(self, run: int, error: bool = False) -> Path:
        """The folder of a committed run (``error``: of a run left in error)."""
        return (self.errors_dir if error else self.runs_dir) / f"run-{run:06d}"

    def committed(self, errors: bool = False) -> set[int]:
        """The runs already committed (their folder is in place, so they are complete); with
        ``errors`` the runs left in error instead."""
        folder = self.errors_dir if errors else self.runs_dir
        done = set()
        if not folder.is_dir():
            return done
        for entry in folder.iterdir():
            name = entry.name
            if name.startswith("run-") and name[4:].isdigit() and (entry / "RUN.json").is_file():
                done.add(int(name[4:]))
        return done

    def record_attempt(self, event: dict[str, Any]) -> None:
        """Append one attempt event to ``attempts.jsonl`` (flushed at once; thread-safe)."""
        line = json.dumps({"session": self.session, **event}, default=str)
        with self._lock, open(self.root / "attempts.jsonl", "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()

    def earlier_attempts(self) -> dict[int, list[dict[str, Any]]]:
        """Attempts of earlier sessions that started and never ended (the campaign was stopped
        while they flew), by run."""
        path = self.root / "attempts.jsonl"
        if not path.is_file():
            return {}
        started: dict[tuple, dict] = {}
        ended: set[tuple] = set()
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                event = json.loads(line)
            except ValueError:
                continue  # a line cut by a kill
            if event.get("session") == self.session:
                continue
            key = (event.get("session"), event.get("run"), event.get("attempt"))
            if event.get("event") == "started":
                started[key] = event
            else:
                ended.add(key)
        out: dict[int, list[dict[str, Any]]] = {}
        for key, event in started.items():
            if key not in ended and isinstance(event.get("run"), int):
                out.setdefault(event["run"], []).append(
                    {"session": key[0], "attempt": key[2], "worker": event.get("worker"),
                     "status": "interrupted", "message": "the campaign was stopped while it flew"})
        return out

    def commit(self, run: int, record: dict[str, Any], files: dict[str, bytes]) -> bool:
        """Publish a run's folder (RUN.json, its files) in one rename; False when the run was
        already committed (its second result is dropped: no run is counted twice).

        A run left in ``error`` goes to ``errors/`` instead, replacing an earlier error record of
        it; a run committed to ``runs/`` removes its error record.
        """
        import shutil

        from flatuav.outputs import staged_folder

        error = record["status"] == "error"
        target = self.run_dir(run, error)
        if self.run_dir(run).exists():
            return False
        if error:
            self.errors_dir.mkdir(exist_ok=True)
            shutil.rmtree(target, ignore_errors=True)
        with staged_folder(target, what="-o") as staged:
            for name, data in files.items():
                (staged.path / Path(name).name).write_bytes(data)
            (staged.path / "RUN.json").write_text(json.dumps(record, indent=1, default=str))
        if staged.committed and not error:
            shutil.rmtree(self.run_dir(run, True), ignore_errors=True)
        return staged.committed

    def records(self) -> list[dict[str, Any]]:
        """RUN.json of every committed run and of every run left in error, by run number."""
        out = []
        done = self.committed()
        where = {run: False for run in done}
        where.update({run: True for run in self.committed(errors=True) if run not in done})
        for run in sorted(where):
            try:
                out.append(json.loads((self.run_dir(run, where[run]) / "RUN.json").read_text()))
            except (OSError, ValueError):
                continue
        return out

    def write_table(self, records: list[dict[str, Any]], varied: list[str]):
        """Rebuild ``runs.parquet`` from ``records`` (one row per committed run); returns the
        DataFrame."""
        import pandas as pd

        from flatuav.outputs import atomic_output

        rows = []
        for rec in records:
            metrics = rec.get("metrics") or {}
            row = {"run": rec["run"], "seed": rec["seed"], "status": rec["status"],
                   "attempts": flown_attempts(rec),
                   "worker": rec.get("worker") or "", "backend": rec.get("backend") or ""}
            for name in varied:
                row[name] = rec.get("params", {}).get(name)
            row["sim_s"] = rec.get("sim_s")
            row["wall_s"] = rec.get("wall_s")
            for key in METRIC_COLUMNS[2:]:
                row[key] = metrics.get(key)
            row["grasp"] = bool(metrics.get("grasp", False)) if rec["status"] != "error" else None
            row["message"] = rec.get("message") or ""
            rows.append(row)
        columns = [*RUN_COLUMNS, *varied, *METRIC_COLUMNS, "message"]
        frame = pd.DataFrame(rows, columns=columns)
        for key in ("tracking_rms_m", "closest_approach_m", "tip_closest_approach_m",
                    "grip_time_distance_m", "lowest_height_m", "sim_s", "wall_s"):
            frame[key] = pd.to_numeric(frame[key], errors="coerce").astype("float64")
        frame["grasp"] = frame["grasp"].astype("boolean")
        frame["run"] = frame["run"].astype("int64")
        frame["seed"] = frame["seed"].astype("int64")
        frame["attempts"] = frame["attempts"].astype("int64")
        with atomic_output(self.root / "runs.parquet", what="-o") as tmp:
            frame.to_parquet(tmp, index=False, engine="pyarrow")
        return frame
