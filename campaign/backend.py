"""The contract every campaign backend implements (one run in, one outcome out) and the backend
table, the one place a backend is registered. Frames: whatever the run's files say (PX4 local NED).
"""

from __future__ import annotations

import importlib
import importlib.util
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatuav.hil.conditions import FlightConditions

    from .params import Parameter

__all__ = ["BACKENDS", "BackendEntry", "CancelFlag", "REPORT_OPTIONS", "RunOutcome", "RunRequest",
           "STATUSES", "backend_entry"]

#: A run's status: ``ok`` it flew to the end (the grasp may still be a miss), ``failed`` the
#: flight did not finish (a crash, a failsafe, a take-off that did not complete: a result, never
#: retried), ``error`` the infrastructure failed (a process died, a worker was lost: retried).
STATUSES = ("ok", "failed", "error")
#: The ``flatuav report`` options a backend may give for its log (:attr:`RunOutcome.report_options`).
REPORT_OPTIONS = ("truth", "offset_s", "align")


class CancelFlag:
    """A cooperative stop request for one run: the backend checks :meth:`is_set` at natural
    points (each control period, each wait) and returns ``error`` soon after it is set.

    It travels inside a :class:`RunRequest` (pickled to a worker, it arrives clear); on the worker
    the campaign's watchdog sets it when the wall-clock limit passes or the campaign is stopped.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = ""

    def set(self, reason: str) -> None:
        """Ask the run to stop, saying why (``"wall-clock watchdog: 600 s"``)."""
        if not self._event.is_set():
            self.reason = reason
        self._event.set()

    def is_set(self) -> bool:
        """True once a stop was asked."""
        return self._event.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s`` wall seconds or until set; True when set."""
        return self._event.wait(timeout_s)

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, _state: dict) -> None:
        self.__init__()


@dataclass
class RunRequest:
    """Everything one run needs; it travels to the worker with the run (no shared file system).

    Attributes
    ----------
    campaign:
        The campaign's id (its fingerprint, short), for names and logs.
    run, attempt:
        The run's number (0-based) and this attempt's (1-based; at most 3).
    seed:
        The run's own seed, from (campaign seed, run) alone (:func:`flatuav.campaign.sampling.run_seed`).
    backend:
        The backend's name in :data:`BACKENDS`.
    inputs:
        The run's input files by name, as bytes: ``plan.json`` (PLAN.json, local NED), and when
        given ``vehicle.toml`` and ``gains.toml``.
    params:
        The sampled values, named as in the spec's ``[vary]`` (SI units as in the parameter table).
    conditions:
        The sampled :class:`~flatuav.hil.conditions.FlightConditions` (nominal where not varied;
        its seed is the run's seed).
    options:
        The backend's settings from ``[campaign]``: ``controller``, ``hover_s``, ``hold_s``,
        ``drag_feedforward`` (those in its :attr:`BackendEntry.options`), and ``stop_event`` (the
        campaign's Dask event).
    px4_params:
        PX4 parameters to set before take-off (``px4.NAME`` values), by PX4 name.
    px4_build:
        The PX4 build folder on the worker (the same path on every worker), or None.
    sim_timeout_s:
        Longest flight in simulated seconds; a flight still going then ends ``failed``.
    wall_timeout_s:
        The wall-clock watchdog behind it: when it passes, :attr:`cancel` is set.
    cancel:
        The cooperative stop flag (:class:`CancelFlag`).
    """

    campaign: str
    run: int
    attempt: int
    seed: int
    backend: str
    inputs: dict[str, bytes]
    params: dict[str, Any]
    conditions: FlightConditions
    options: dict[str, Any] = field(default_factory=dict)
    px4_params: dict[str, float] = field(default_factory=dict)
    px4_build: str | None = None
    sim_timeout_s: float = 600.0
    wall_timeout_s: float = 1800.0
    cancel: CancelFlag = field(default_factory=CancelFlag)


@dataclass
class RunOutcome:
    """What a backend returns for one run (it never raises for what happened in flight).

    Attributes
    ----------
    status:
        One of :data:`STATUSES`.
    retryable:
        For ``error``: True when the infrastructure failed and flying again may succeed (a process
        died, PX4's simulated sensors stopped after arming); never True for ``ok``/``failed``.
    message:
        What the vehicle (or the infrastructure) said, in its own words: PX4's STATUSTEXTs, the
        simulator's reason for ending the flight; "" when there is nothing to say.
    sim_s, wall_s:
        Simulated and wall-clock seconds the flight took.
    metrics:
        Numbers the backend measured itself (optional; the campaign reads the log for the
        report's numbers), JSON-able.
    files:
        Output files by name, as bytes (logs, PX4's console output); they come back to the
        campaign's folder through Dask.
    log:
        The name in ``files`` of the log to report on (the flight's ground truth where there is
        one), or None when there is no log.
    report_options:
        How ``flatuav report``'s code reads ``log`` (its options, see :data:`REPORT_OPTIONS`):
        ``truth``, the name in ``files`` of another log of the same flight on the same clock
        with the plant's ground truth (``--truth``: the grasp is judged on it; PX4's ULog with
        the bridge's MCAP); ``offset_s``, the log time of the plan's t = 0, s (``--offset``);
        ``align``, ``"time"`` or ``"geometry"`` (``--align``). Empty: the log alone, as is.
    """

    status: str
    retryable: bool = False
    message: str = ""
    sim_s: float = 0.0
    wall_s: float = 0.0
    metrics: dict[str, Any] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    log: str | None = None
    report_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"run status must be one of {', '.join(STATUSES)}, got {self.status!r}")
        if self.status != "error":
            self.retryable = False
        if self.log is not None and self.log not in self.files:
            raise ValueError(f"the outcome names log {self.log!r}, which is not in its files")
        unknown = sorted(set(self.report_options) - set(REPORT_OPTIONS))
        if unknown:
            raise ValueError(f"report option {unknown[0]!r} is not one of {', '.join(REPORT_OPTIONS)}")
        truth = self.report_options.get("truth")
        if truth is not None and truth not in self.files:
            raise ValueError(f"the outcome names truth log {truth!r}, which is not in its files")


@dataclass(frozen=True)
class BackendEntry:
    """One backend in :data:`BACKENDS`.

    Attributes
    ----------
    name:
        Its name in ``[campaign].backend``.
    description:
        One line for the documentation.
    module, function:
        Where the function flying one run lives: ``function(request: RunRequest) -> RunOutcome``,
        imported on the worker. ``module`` None: not available in this build (``unavailable``
        says why).
    targets:
        What the backend can vary (:data:`flatuav.campaign.params.TARGETS`).
    needs_px4:
        True when runs need a PX4 build on the workers (``[campaign].px4`` or ``--px4``).
    resources:
        Dask worker resources one run holds (e.g. ``{"px4": 1}``: one PX4 instance per worker
        slot); ``{}`` for none.
    prefetch:
        True for short runs: a second run waits on each worker slot, so the worker never waits
        for the campaign between runs (a run parked on a worker that dies was never started
        and is sent again without counting an attempt). False: one run per slot at a time.
    check:
        Optional ``module:function`` called in the campaign process before anything starts with
        the parsed spec (e.g. checking ``px4.NAME`` against the build's parameter list); it
        raises :class:`flatuav.errors.InputError`.
    can_vary:
        Optional ``module:function(parameter) -> str | None`` saying why the backend cannot vary
        one of its targets' parameters (None: it can).
    options:
        The backend-specific ``[campaign]`` keys it honours (``controller``, ``hover_s``,
        ``hold_s``); a spec giving another backend's key is refused.
    unavailable:
        Why a registered backend cannot run in this build.
    """

    name: str
    description: str
    module: str | None
    function: str
    targets: frozenset[str]
    needs_px4: bool = False
    resources: dict[str, float] = field(default_factory=dict)
    prefetch: bool = False
    check: str | None = None
    can_vary: str | None = None
    options: frozenset[str] = frozenset()
    unavailable: str = ""

    def available(self) -> str | None:
        """Why this backend cannot run here, or None."""
        if self.module is None:
            return self.unavailable or "not available in this build"
        if importlib.util.find_spec(self.module) is None:
            return f"its module {self.module} is not installed in this build"
        return None

    def fly_function(self) -> Callable[[RunRequest], RunOutcome]:
        """The function flying one run (imported now)."""
        return getattr(importlib.import_module(self.module), self.function)

    def why_not(self, parameter: Parameter) -> str | None:
        """Why this backend cannot vary ``parameter``, or None."""
        if parameter.target not in self.targets:
            return (f"backend {self.name} cannot vary {parameter.target} parameters (it varies "
                    f"{', '.join(sorted(self.targets))})")
        if self.can_vary is not None:
            return _hook(self.can_vary)(parameter)
        return None

    def run_check(self, spec: Any) -> None:
        """Run :attr:`check` on the parsed spec (raises InputError)."""
        if self.check is not None:
            _hook(self.check)(spec)


def _hook(path: str) -> Callable:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


#: The backends, by name: adding one is one entry here.
BACKENDS: dict[str, BackendEntry] = {
    entry.name: entry for entry in (
        BackendEntry(
            "closed-loop", "the plant and the SM-PID (or PID) in-process, no MAVLink: "
            "thousands of runs in minutes", "flatuav.campaign.backend_closed_loop", "fly_run",
            frozenset({"conditions", "gains", "model", "limits"}), prefetch=True,
            can_vary="flatuav.campaign.backend_closed_loop:why_not",
            options=frozenset({"controller", "hover_s", "hold_s"})),
        BackendEntry(
            "px4", "real PX4 SITL flying the plant through flatuav hil in lockstep",
            "flatuav.campaign.backend_px4", "fly_run",
            frozenset({"conditions", "model", "limits", "px4"}), needs_px4=True,
            resources={"px4": 1}, check="flatuav.campaign.backend_px4:check_spec",
            options=frozenset({"drag_feedforward"})),
        BackendEntry(
            "builtin", "the built-in MAVLink vehicle flown through MAVSDK offboard on its lockstep "
            "clock", "flatuav.campaign.backend_builtin", "fly_run",
            frozenset({"conditions", "gains", "model", "limits"}), prefetch=True,
            can_vary="flatuav.campaign.backend_builtin:why_not",
            options=frozenset({"controller", "hover_s"})),
    )
}


def backend_entry(name: str) -> BackendEntry | None:
    """The entry of backend ``name``, or None."""
    return BACKENDS.get(name)
