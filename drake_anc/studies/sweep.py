"""Monte-Carlo and grid studies over uncertainty and gains (the computation):
the study file read and checked (:func:`load_study`, :class:`Study`), its
runs planned (:func:`points`, :func:`make_scenario`, the derived variables
:data:`DERIVED`), one run made and recorded (:func:`run_one`: its records
under ``runs/<id>``, the id the hash of its resolved scenario), the table and
the plots (:func:`report_rows`, :func:`write_table`, :func:`write_plots`).
``drake_anc.cli.sweep`` is the app; :mod:`.runner` runs the runs.

See docs/studies.md (the fields, the variables, the study folder)."""

import copy
import csv
import dataclasses
import difflib
import functools
import hashlib
import io
import itertools
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors  # noqa: E402
import matplotlib.patches  # noqa: E402
import matplotlib.ticker  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..outputs.files import atomic_savez, atomic_write_text, json_safe  # noqa: E402
from ..outputs.metrics import (jacobian_report, orientation_error_angle, pickup_report, steady_window,  # noqa: E402
                               task_errors)
from ..outputs.plots import save_figure  # noqa: E402
from ..outputs.reporting import quiet_numerics, report_attempt  # noqa: E402
from ..paths import studies_dir  # noqa: E402
from ..resolution import resolve, resolve_robot  # noqa: E402
from ..run import simulate  # noqa: E402
from ..scenario import (AdaptiveNn, Scenario, ScenarioError, dump_yaml, is_valid_name, load_scenario,  # noqa: E402
                        load_yaml)
from .errors import StudyError  # noqa: E402, F401 - raised here, and imported from here by the study modules


def _kinematic_error(s: Scenario, value: float, rng) -> None:
    """phi_hat(0) = phi (1 +- value), a random sign per parameter (phi: the
    model file's values), clipped to the bounds."""
    robot = resolve_robot(s.robot)
    signs = rng.choice([-1.0, 1.0], size=robot.true_phi.size)
    est = np.clip(robot.true_phi * (1.0 + value * signs), robot.lower, robot.upper)
    k = s.robot.kinematic_parameters
    k.initial_estimate, k.lower, k.upper = est.tolist(), robot.lower.tolist(), robot.upper.tolist()


def _gain_scale(s: Scenario, value: float, rng) -> None:
    """K1, Kp and Kv of the paper's controller scaled together by ``value``."""
    c = s.controller
    if not isinstance(c, AdaptiveNn):
        raise StudyError(f"gain_scale: scales the paper's controller's gains; this study's controller is "
                         f"{type(c).__name__}")
    if c.K1 is None:  # the arm's default, sized by resolve
        c.K1 = resolve(s, warn=False).controller.K1
    c.K1 = (np.asarray(c.K1) * value).tolist()
    c.Kp = (np.asarray(c.Kp) * value).tolist()
    c.Kv = (np.asarray(c.Kv) * value).tolist()


def _initial_pose_offset(s: Scenario, value: float, rng) -> None:
    """Initial joint angles offset by uniform(-value, value) rad per joint,
    kept inside the joints' ranges (Section V starts joint 3 2e-6 rad below
    its upper limit)."""
    robot = resolve_robot(s.robot)
    q0 = robot.initial_positions  # (the arm's default where the scenario leaves it out)
    q = np.clip(q0 + rng.uniform(-value, value, size=q0.size), robot.joint_lower, robot.joint_upper)
    s.robot.initial_positions = q.tolist()


DERIVED = {
    "kinematic_error": _kinematic_error,
    "gain_scale": _gain_scale,
    "initial_pose_offset": _initial_pose_offset,
    "payload_mass": lambda s, v, rng: setattr(s.robot, "payload_mass", float(v)),
    "friction_scale": lambda s, v, rng: setattr(s.robot, "friction_scale", float(v)),
    "disturbance_scale": lambda s, v, rng: setattr(s.robot, "disturbance_scale", float(v)),
}


@dataclass
class Study:
    name: str
    base: Scenario
    steady_after: float = 5.0
    success_position_rms: float = 0.01
    grid: Dict[str, List[float]] = field(default_factory=dict)
    samples: int = 0
    seed: int = 0
    vary: Dict[str, tuple] = field(default_factory=dict)
    source: dict = field(default_factory=dict)
    #: (point, resolved scenario) of every run, made and validated by load_study.
    runs: List[tuple] = field(default_factory=list)


_STUDY_KEYS = {"name", "base_scenario", "overrides", "steady_after", "success_position_rms",
               "grid", "monte_carlo"}


def read_study_text(path: Path) -> str:
    """The text of a study file, or a :class:`StudyError` that says why not."""
    path = Path(path)
    if path.is_dir():
        raise StudyError(f"study {str(path)!r} is a directory, not a study file")
    if not path.exists():
        shipped = sorted(p.stem for p in studies_dir().glob("*.yaml"))
        hint = f"; shipped studies: {', '.join(shipped)}" if shipped else ""
        raise StudyError(f"study file {str(path)!r} does not exist{hint}")
    if not path.is_file():
        raise StudyError(f"study {str(path)!r} is not a regular file")
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError(f"{path}: cannot be read: {' '.join(str(e).split())}") from None


def resolve_study_path(name) -> Path:
    """A study file: an existing path, or the name of a shipped one
    (``uncertainty``, ``gain_claim``, ...)."""
    path = Path(name)
    if not path.exists() and not path.suffix and (studies_dir() / f"{name}.yaml").is_file():
        return studies_dir() / f"{name}.yaml"
    return path


def load_study(path) -> Study:
    """The study of the file ``path`` (or a shipped study's name), every
    run made and checked; a :class:`StudyError` naming the field otherwise."""
    path = resolve_study_path(path)
    raw = _read_fields(path)
    name = raw.get("name", path.stem)
    if not is_valid_name(name):
        raise StudyError(f"name: must be letters, digits, '_', '-' or '.' (not first), at most 64, got {name!r}")
    base = _base_scenario(path, raw)
    study = Study(name=name, base=base, source=raw)
    for key in ("steady_after", "success_position_rms"):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise StudyError(f"{key}: must be a non-negative number, got {v!r}")
            setattr(study, key, float(v))
    study.grid = _grid(base, raw.get("grid") or {})
    if raw.get("monte_carlo") is not None:
        study.samples, study.seed, study.vary = _monte_carlo(base, raw["monte_carlo"])
    if not study.grid and not study.samples:
        raise StudyError("a study needs a grid, a monte_carlo section, or both")
    # Every run must be a valid scenario: fail now, not in a worker.
    study.runs = [(point, make_scenario(study, point)) for point in points(study)]
    return study


def _read_fields(path: Path) -> dict:
    """The study file's mapping of known study fields."""
    text = read_study_text(path)
    try:
        raw = load_yaml(text)
    except (yaml.YAMLError, ValueError, TypeError, AttributeError, OverflowError) as e:  # see load_scenario
        raise StudyError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise StudyError(f"{path}: expected a mapping of study fields, got {type(raw).__name__}")
    unknown = [k for k in raw if k not in _STUDY_KEYS]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), sorted(_STUDY_KEYS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise StudyError(f"{unknown[0]}: unknown study field{hint}; known: {', '.join(sorted(_STUDY_KEYS))}")
    return raw


def _base_scenario(path: Path, raw: dict) -> Scenario:
    """The study's ``base_scenario`` (relative to the study file, or a
    shipped name; the default scenario without it) with its ``overrides``."""
    base_file = raw.get("base_scenario")
    try:
        if base_file is not None:
            if not isinstance(base_file, str) or not base_file:
                raise StudyError(f"base_scenario: expected a file name or a shipped scenario's name, got {base_file!r}")
            base_path = Path(base_file)
            if not base_path.is_absolute() and (path.parent / base_path).exists():
                base_path = path.parent / base_path
            base = load_scenario(base_path)
        else:
            base = load_scenario()
    except ScenarioError as e:
        raise StudyError(f"base_scenario: {e}") from None
    overrides = raw.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise StudyError(f"overrides: expected a mapping of scenario fields, got {overrides!r}")
    if overrides:
        try:
            base = load_scenario(data=dump_yaml(overrides), defaults=base)
        except ScenarioError as e:
            raise StudyError(f"overrides: {e}") from None
    return base


def _grid(base: Scenario, grid) -> Dict[str, List[float]]:
    """The study's ``grid``: ``{variable: [values]}``, each checked."""
    if not isinstance(grid, dict):
        raise StudyError(f"grid: expected a mapping of variable: [values], got {grid!r}")
    out = {}
    for var, values in grid.items():
        _check_variable(base, var, f"grid.{var}")
        if not isinstance(values, list) or not values:
            raise StudyError(f"grid.{var}: expected a non-empty list of values, got {values!r}")
        for i, v in enumerate(values):
            _check_number(v, f"grid.{var}[{i}]")
        out[var] = [float(v) for v in values]
    return out


def _monte_carlo(base: Scenario, mc):
    """The study's ``monte_carlo`` section: ``(samples, seed, {variable: (lo, hi)})``."""
    if not isinstance(mc, dict) or set(mc) - {"samples", "seed", "vary"}:
        raise StudyError("monte_carlo: expected a mapping with samples, seed, vary")
    samples = mc.get("samples", 0)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise StudyError(f"monte_carlo.samples: must be a positive integer, got {samples!r}")
    seed = mc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"monte_carlo.seed: must be a non-negative integer, got {seed!r}")
    vary = mc.get("vary") or {}
    if not isinstance(vary, dict) or not vary:
        raise StudyError("monte_carlo.vary: expected a non-empty mapping of variable: {uniform: [lo, hi]}")
    out = {}
    for var, dist in vary.items():
        _check_variable(base, var, f"monte_carlo.vary.{var}")
        if not (isinstance(dist, dict) and list(dist) == ["uniform"] and isinstance(dist["uniform"], list)
                and len(dist["uniform"]) == 2):
            raise StudyError(f"monte_carlo.vary.{var}: expected {{uniform: [lo, hi]}}, got {dist!r}")
        lo, hi = (_check_number(v, f"monte_carlo.vary.{var}.uniform[{i}]") for i, v in enumerate(dist["uniform"]))
        if lo > hi:
            raise StudyError(f"monte_carlo.vary.{var}.uniform: lower {lo} above upper {hi}")
        out[var] = (lo, hi)
    return samples, seed, out


def merge_overrides(base: dict, over: dict) -> dict:
    """``base`` with the (nested) mapping ``over`` written over it."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_overrides(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _check_number(v, name) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise StudyError(f"{name}: expected a finite number, got {v!r}")
    return float(v)


def _check_variable(base: Scenario, var: str, name: str) -> None:
    if var in DERIVED:
        return
    obj = base
    parts = var.split(".")
    for i, part in enumerate(parts):
        if obj is None and i > 1:  # an optional section (robot.sensor, ...) the base leaves out
            section = ".".join(parts[:i])
            raise StudyError(f"{name}: the base scenario leaves {section} out; give it (in overrides) to vary {var}")
        if not dataclasses.is_dataclass(obj) and not hasattr(obj, "__fields__"):
            raise StudyError(f"{name}: {var!r} is not a scenario field")
        if not hasattr(obj, part):
            raise StudyError(f"{name}: {var!r} is neither a scenario field nor one of {', '.join(DERIVED)}")
        parent, obj = obj, getattr(obj, part)
    if obj is None:  # a field left to the arm's default: its type says what it holds
        obj = _optional_kind(parent, parts[-1])
        if obj in (float, list):
            return
    if not isinstance(obj, (int, float, list)) or isinstance(obj, bool):
        raise StudyError(f"{name}: {var!r} is not a numeric field")


def _optional_kind(obj, field_name):
    """``float`` or ``list`` for an ``Optional[float]`` / ``Optional[list[float]]``
    scenario field (left to the arm's default), else None."""
    kind = typing.get_type_hints(type(obj)).get(field_name)
    inner = [a for a in typing.get_args(kind) if a is not type(None)]
    if len(inner) != 1:
        return None
    return list if typing.get_origin(inner[0]) is list else inner[0] if inner[0] is float else None


def points(study: Study) -> List[dict]:
    """Every run of the study: {variable: value, "_sample": k}."""
    out = []
    if study.grid:
        names = list(study.grid)
        for values in itertools.product(*(study.grid[n] for n in names)):
            out.append(dict(zip(names, values)))
    if study.samples:
        rng = np.random.default_rng(study.seed)
        base_points = out or [{}]
        mc = []
        for bp in base_points:
            for k in range(study.samples):
                p = dict(bp)
                for var, (lo, hi) in study.vary.items():
                    p[var] = float(rng.uniform(lo, hi))
                p["_sample"] = k
                mc.append(p)
        out = mc
    return out


def make_scenario(study: Study, point: dict) -> Scenario:
    s = copy.deepcopy(study.base)
    rng = np.random.default_rng([study.seed, point.get("_sample", 0)])
    for var, value in point.items():
        if var == "_sample":
            continue
        if var in DERIVED:
            DERIVED[var](s, value, rng)
            continue
        *parents, leaf = var.split(".")
        obj = s
        for part in parents:
            obj = getattr(obj, part)
        current = getattr(obj, leaf)
        if current is None and _optional_kind(obj, leaf) is list:  # left to the arm's default: its size
            arm_default = resolve(s, warn=False).scenario
            for part in [*parents, leaf]:
                arm_default = getattr(arm_default, part)
            setattr(obj, leaf, [float(value)] * len(arm_default))
        elif isinstance(current, list):
            setattr(obj, leaf, [float(value)] * len(current))
        elif isinstance(current, int):
            if float(value) != int(value):
                raise StudyError(f"{var}: integer field, got {value}")
            setattr(obj, leaf, int(value))
        else:
            setattr(obj, leaf, float(value))
    s.name = f"{study.name}"
    try:
        resolve(s, warn=False)  # (a study's runs warn in their records, not on the terminal)
    except ScenarioError as e:
        raise StudyError(f"run {point}: {e}") from None
    return s


def run_id(scenario_yaml: str) -> str:
    return hashlib.sha1(scenario_yaml.encode()).hexdigest()[:12]


#: The error histories each run stores (``runs/<id>.npz``).
HISTORIES = ("t", "position_error_m", "orientation_error_deg", "torque_norm_Nm")


def steady_columns(t, ep, angle, steady_after) -> dict:
    """The steady-window columns of a run from its error histories: after
    ``steady_after`` seconds or, for a run that ends before, the whole run
    (``steady_window_whole_run`` and the note say so)."""
    t, ep, angle = (np.asarray(a, dtype=float).ravel() for a in (t, ep, angle))
    window_start, m, note = steady_window(t, steady_after)

    def stat(fn, x):
        x = x[np.isfinite(x)]
        return float(fn(x)) if x.size else None

    return {
        "steady_window_start_s": float(window_start),
        "steady_window_whole_run": note is not None,
        "steady_window_note": note,
        "steady_position_rms_m": stat(lambda x: np.sqrt(np.mean(x ** 2)), ep[m]),
        "steady_position_peak_m": stat(np.max, ep[m]),
        "steady_orientation_rms_deg": stat(lambda x: np.sqrt(np.mean(x ** 2)), angle[m]),
        "steady_orientation_peak_deg": stat(np.max, angle[m]),
    }


def pickup_columns(t, ep, pickup_time, steady_after) -> dict:
    """A pick-up's columns from a run's error histories
    (``outputs.metrics.pickup_report``): the RMS before it (from
    ``steady_after``), the peak in the 2 s after it, the time until a 0.5 s
    window's RMS is back within 1.5x, the steady RMS without those 2 s."""
    r = pickup_report(t, ep, pickup_time, steady_after)
    return {"pickup_rms_before_m": r["rms_before_m"], "pickup_peak_error_m": r["peak_after_m"],
            "pickup_recovery_s": r["recovery_s"],
            "steady_position_rms_excluding_pickup_m": r["steady_rms_excluding_pickup_m"]}


def run_one(scenario_yaml: str, point: dict, steady_after: float, runs_dir: str) -> dict:
    """One run (on a worker or in this process): simulate, reduce to metrics,
    write ``runs/<id>.yaml``, ``.npz`` and last ``.json``.  A diverged run is
    a result like any other; a metric that cannot be computed on its logs is
    None (``metric_errors`` says which), never an exception."""
    resolved = resolve(load_scenario(data=scenario_yaml), warn=False)
    robot = resolved.robot
    rid = run_id(scenario_yaml)
    result = simulate(resolved)
    logs = result.logs
    t = logs["t"]
    problems = []

    attempt = functools.partial(report_attempt, problems)  # a metric must not cost the run

    def errors():
        ep_vec, eq = task_errors(logs)
        return np.linalg.norm(ep_vec, axis=1), np.degrees(orientation_error_angle(eq))

    nan = np.full(len(t), np.nan)
    ep, angle = attempt("errors", errors, (nan, nan))
    tau = logs["tau"]
    tau_norm = attempt("torque", lambda: np.linalg.norm(tau, axis=1), nan)

    def stat(fn, x):
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        return float(fn(x)) if x.size else None

    has = len(t) > 0
    row = {
        "run_id": rid,
        **{k: v for k, v in point.items()},
        "diverged": result.diverged,
        "divergence_time": result.divergence.time if result.divergence else None,
        "divergence_signal": result.divergence.signal if result.divergence else None,
        "divergence_message": result.divergence.message if result.divergence else None,
        "simulated_time": result.simulated_time,
        **attempt("steady window", lambda: steady_columns(t, ep, angle, steady_after), {}),
        "torque_peak_Nm": attempt("torque", lambda: stat(np.max, np.abs(tau).ravel())),
        "torque_rms_Nm": attempt("torque", lambda: stat(lambda x: np.sqrt(np.mean(x ** 2)), tau.ravel())),
        "final_phi_error": attempt("phi_hat", lambda: float(np.linalg.norm(logs["phi_hat"][-1] - robot.true_phi)))
        if has and "phi_hat" in logs else None,
        "initial_phi_error": attempt("phi_hat", lambda: float(np.linalg.norm(logs["phi_hat"][0] - robot.true_phi)))
        if has and "phi_hat" in logs else None,
        "max_Lw": attempt("Lw", lambda: stat(np.max, logs["Lw"].ravel())) if has and "Lw" in logs else None,
        **({f"jacobian_{k}": v for k, v in attempt(
            "jacobian", lambda: jacobian_report(logs, resolved.scenario.controller.max_condition_number), {}).items()
            if k in ("max_condition_number", "damped_time_s", "first_damped_s")}
           if has and "jacobian_condition" in logs else {}),
        "min_phi_hat": attempt("phi_hat", lambda: np.nanmin(logs["phi_hat"], axis=0).tolist())
        if has and "phi_hat" in logs else None,
        "wall_time_s": result.wall_time,
        "startup_s": result.startup_time,
        "scenario_file": f"runs/{rid}.yaml",
        **pickup_row(resolved.scenario.robot.pickup, t, ep, steady_after, attempt),
        "metric_errors": problems,
        "resolve_warnings": list(resolved.warnings),  # a stiff loop, a path out of reach: the run's, not the terminal's
    }
    # The scenario and the error histories (for tables and overlay plots)
    # first, then the json that marks the run finished.
    runs_dir = Path(runs_dir)
    atomic_write_text(runs_dir / f"{rid}.yaml", scenario_yaml)
    atomic_savez(runs_dir / f"{rid}.npz", t=t, position_error_m=ep, orientation_error_deg=angle,
                 torque_norm_Nm=tau_norm)
    atomic_write_text(runs_dir / f"{rid}.json", json.dumps(json_safe(row), indent=1) + "\n")
    return row


def pickup_row(pickup, t, ep, steady_after, attempt) -> dict:
    """``pickup_time`` and :func:`pickup_columns` for a scenario with
    ``robot.pickup``; nothing without one."""
    if pickup is None:
        return {}
    return {"pickup_time": float(pickup.time),
            **attempt("pickup", lambda: pickup_columns(t, ep, pickup.time, steady_after), {})}


def load_histories(path: Path) -> dict:
    """The error histories of a run (``HISTORIES``) as arrays; raises on a
    missing, truncated or corrupt file (and closes it: ``np.load`` of a
    damaged file would leave it open)."""
    with open(path, "rb") as f, np.load(f) as data:
        missing = [k for k in HISTORIES[:3] if k not in data.files]
        if missing:
            raise ValueError(f"the histories lack {', '.join(missing)}")
        out = {k: data[k] for k in data.files}
    if len({out[k].shape[0] for k in HISTORIES[:3]}) != 1:
        raise ValueError("the histories have different lengths")
    return out


def read_run(runs_dir: Path, rid: str) -> dict:
    """The finished run ``rid``'s record with its histories checked; raises
    ``ValueError`` (or ``OSError``) when the record is truncated or corrupt."""
    runs_dir = Path(runs_dir)
    row = json.loads((runs_dir / f"{rid}.json").read_text())
    if not isinstance(row, dict) or row.get("run_id") != rid:
        raise ValueError("the record is not this run's")
    load_histories(runs_dir / f"{rid}.npz")
    return row


def finished_runs(runs_dir: Path, jobs=None):
    """The runs whose record is complete and readable: ``{id: row}``.

    With ``jobs`` (``(id, scenario_yaml, point)`` each) it returns
    ``(done, damaged)``: ``damaged`` lists the ids of the jobs whose stored
    record is truncated or corrupt (a disk full, a hand edit); they count as
    not finished, so they are rerun.  Reads only (:func:`repair_scenario_files`
    writes)."""
    runs_dir = Path(runs_dir)
    if jobs is None:
        out = {}
        for p in sorted(runs_dir.glob("*.json")):
            try:
                out[p.stem] = read_run(runs_dir, p.stem)
            except Exception:  # noqa: BLE001 - numpy and zipfile raise many kinds on a damaged file
                continue
        return out
    done, damaged = {}, []
    for rid, text, _ in jobs:
        if not (runs_dir / f"{rid}.json").exists():
            continue
        try:
            done[rid] = read_run(runs_dir, rid)
        except Exception:  # noqa: BLE001
            damaged.append(rid)
    return done, damaged


def repair_scenario_files(runs_dir: Path, jobs, done) -> int:
    """Writes again the ``runs/<id>.yaml`` of a finished run when it is
    missing or altered (its record and histories are intact, and the job
    says what the scenario is).  Returns how many were written."""
    count = 0
    for rid, text, _ in jobs:
        if rid not in done:
            continue
        scenario_file = Path(runs_dir) / f"{rid}.yaml"
        try:
            intact = scenario_file.read_text() == text
        except (OSError, UnicodeDecodeError):
            intact = False
        if not intact:
            atomic_write_text(scenario_file, text)
            count += 1
    return count


def report_rows(jobs, done, runs_dir: Path, steady_after: float) -> List[dict]:
    """The rows of the finished jobs in the jobs' order, the steady columns
    computed again from each run's histories with ``steady_after``."""
    rows = []
    for rid, _, point in jobs:
        if rid not in done:
            continue
        row = dict(done[rid])
        row.update({k: v for k, v in point.items() if k not in row})
        try:
            data = load_histories(Path(runs_dir) / f"{rid}.npz")
            row.update(steady_columns(data["t"], data["position_error_m"], data["orientation_error_deg"],
                                      steady_after))
            if row.get("pickup_time") is not None:
                row.update(pickup_columns(data["t"], data["position_error_m"], row["pickup_time"], steady_after))
        except Exception:  # noqa: BLE001 - checked by finished_runs; damaged since: keep the stored numbers
            pass
        rows.append(row)
    return rows


def write_table(rows: List[dict], path: Path) -> None:
    """One CSV row per run, one line each (lists as ``a;b;c``, line breaks
    in texts as spaces); the resolved scenario of a run is its
    ``scenario_file`` (``runs/<id>.yaml``), not a cell."""
    keys: List[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)

    def cell(v):
        if isinstance(v, (list, tuple)):
            return ";".join(" ".join(str(x).split()) for x in v)
        if isinstance(v, str):
            return " ".join(v.split())
        return "" if v is None else v

    buffer = io.StringIO()
    w = csv.DictWriter(buffer, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: cell(r.get(k)) for k in keys})
    atomic_write_text(path, buffer.getvalue())


def success(row: dict, threshold: float) -> bool:
    return (not row["diverged"]) and row.get("steady_position_rms_m") is not None \
        and row["steady_position_rms_m"] < threshold


def variables(study: Study) -> List[str]:
    """The swept variables: the grid's, then the Monte-Carlo ones."""
    return list(study.grid) + [v for v in study.vary if v not in study.grid]


def metric_figure(rows: List[dict], study: Study, metric="steady_position_rms_m", scale=1e3,
                  label="steady position error RMS (mm)"):
    """The metric against each swept variable, one panel each.  For a grid
    variable, one line per combination of the other grid variables (through
    the median where Monte-Carlo samples share a grid point, every sample
    drawn); for a Monte-Carlo variable, every run as a point.  Diverged runs
    are red crosses along the top, a run without the metric is left out."""
    names = variables(study)
    fig, axes = plt.subplots(1, len(names), figsize=(4.8 * len(names), 4.0), squeeze=False)
    for ax, var in zip(axes[0], names):
        value = {id(r): (r[metric] * scale if r.get(metric) is not None and not r["diverged"] else np.nan)
                 for r in rows}
        if var in study.grid:
            others = [v for v in study.grid if v != var]
            groups: Dict[tuple, List[dict]] = {}
            for r in rows:
                groups.setdefault(tuple(r.get(o) for o in others), []).append(r)
            for key, members in groups.items():
                xs = sorted({float(r[var]) for r in members})
                medians = []
                for x in xs:
                    ys = np.array([value[id(r)] for r in members if float(r[var]) == x])
                    ys = ys[np.isfinite(ys)]
                    medians.append(float(np.median(ys)) if ys.size else np.nan)
                name = ", ".join(f"{o} = {v:g}" for o, v in zip(others, key)) or None
                line, = ax.plot(xs, medians, "o-", label=name)
                if study.samples:
                    pts = [(float(r[var]), value[id(r)]) for r in members if np.isfinite(value[id(r)])]
                    if pts:
                        ax.plot(*zip(*pts), ".", color=line.get_color(), alpha=0.4)
        else:
            pts = [(float(r[var]), value[id(r)]) for r in rows if np.isfinite(value[id(r)])]
            if pts:
                ax.plot(*zip(*pts), "o", alpha=0.7)
        bad = [float(r[var]) for r in rows if r["diverged"]]
        if bad:
            ax.plot(bad, [0.97] * len(bad), "rx", transform=ax.get_xaxis_transform(), clip_on=False,
                    label=f"diverged ({len(bad)})")
        finite = [v for v in value.values() if np.isfinite(v)]
        if finite and min(finite) > 0 and max(finite) / min(finite) > 20:
            ax.set_yscale("log")
        xs = np.array([float(r[var]) for r in rows])
        # A grid's values spanning decades are read on a log axis; Monte-Carlo
        # draws are uniform, so a draw near 0 must not stretch the axis.
        if not study.samples and xs.size and xs.min() > 0 and xs.max() / xs.min() > 20:
            ax.set_xscale("log")
        ax.set_xlabel(var)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{study.name}: {label} against the swept variables")
    fig.tight_layout()
    return fig


def heatmap_figure(rows: List[dict], study: Study, metric="steady_position_rms_m", scale=1e3,
                   label="position error RMS (mm)"):
    """The metric over the first two grid variables (one panel per value of
    a third), a cell per grid point: its median over the runs there that
    did not diverge, and "stopped" (hatched) where a run there did not
    succeed (diverged, or ``metric`` at or above ``success_position_rms``),
    or "k/n stopped" when only some did; "not run" has no finished run.  The
    colours span the values up to the success threshold."""
    names = list(study.grid)
    x_var, y_var = names[0], names[1]
    panel_var = names[2] if len(names) > 2 else None
    xs, ys = study.grid[x_var], study.grid[y_var]
    panels = study.grid[panel_var] if panel_var else [None]
    cells = {}
    for r in rows:
        key = (float(r[x_var]), float(r[y_var]), float(r[panel_var]) if panel_var else None)
        cells.setdefault(key, []).append(r)
    finite = [r[metric] * scale for r in rows if r.get(metric) is not None and not r["diverged"]
              and np.isfinite(r[metric]) and r[metric] > 0]
    lo, hi = (min(finite), max(finite)) if finite else (1.0, 1.0)
    if study.success_position_rms * scale > lo:  # the colours span the runs that succeed; above: the top colour
        hi = min(hi, study.success_position_rms * scale)
    norm = (matplotlib.colors.LogNorm(lo, hi) if hi > 10 * lo else
            matplotlib.colors.Normalize(lo, hi) if hi > 1.001 * lo else matplotlib.colors.Normalize(0.0, 2 * hi))
    cmap = plt.get_cmap("viridis")
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels) + 1.6, 3.9), squeeze=False,
                             constrained_layout=True)
    image = None
    for ax, pv in zip(axes[0], panels):
        grid = np.full((len(ys), len(xs)), np.nan)
        for j, y in enumerate(ys):
            for i, x in enumerate(xs):
                members = cells.get((float(x), float(y), None if pv is None else float(pv)), [])
                if not members:
                    ax.text(i, j, "not run", ha="center", va="center", fontsize=7, color="0.4")
                    continue
                v = [r[metric] * scale for r in members if r.get(metric) is not None and not r["diverged"]]
                v = [x_ for x_ in v if np.isfinite(x_)]
                grid[j, i] = np.median(v) if v else np.nan
                stopped = sum(not success(r, study.success_position_rms) for r in members)
                text = ("—" if not v else f"{grid[j, i]:.3g}")
                if stopped:
                    text = (("stopped" + (f"\n{text}" if v else "\n(diverged)")) if stopped == len(members)
                            else f"{text}\n{stopped}/{len(members)} stopped")
                    ax.add_patch(matplotlib.patches.Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False, hatch="xx",
                                                              edgecolor="0.3", lw=0))
                dark = bool(v) and sum(cmap(norm(grid[j, i]))[:3] * np.array([0.299, 0.587, 0.114])) < 0.5
                ax.text(i, j, text, ha="center", va="center", fontsize=7,
                        color="w" if dark and not stopped else "k")
        image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap=cmap, norm=norm, aspect="auto")
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set_xlabel(x_var)
        if ax is axes[0, 0]:
            ax.set_ylabel(y_var)
        if panel_var:
            ax.set_title(f"{panel_var} = {pv:g}", fontsize=9)
    if image is not None and finite:
        bar = fig.colorbar(image, ax=list(axes[0]), label=label, shrink=0.9)
        bar.ax.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        bar.ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    fig.suptitle(f"{study.name}: {label} after {study.steady_after:g} s; stopped: diverged or RMS >= "
                 f"{study.success_position_rms * scale:g} mm", fontsize=10)
    return fig


def write_plots(rows: List[dict], study: Study, folder: Path) -> List[str]:
    """``error_distributions.png``; for a study with swept variables,
    ``metric_vs_variables.png`` and ``success_rate.png``; for a grid of two
    or three variables, ``heatmap.png`` (:func:`heatmap_figure`)."""
    written = []
    good = [r for r in rows if r.get("steady_position_rms_m") is not None and not r["diverged"]]
    with quiet_numerics():
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        if good:
            axes[0].hist([r["steady_position_rms_m"] * 1e3 for r in good], bins=min(30, max(5, len(good))))
            ori = [r["steady_orientation_rms_deg"] for r in good if r.get("steady_orientation_rms_deg") is not None]
            if ori:
                axes[1].hist(ori, bins=min(30, max(5, len(ori))))
        axes[0].set_xlabel("steady position error RMS (mm)")
        axes[1].set_xlabel("steady orientation error RMS (deg)")
        threshold = getattr(study, "success_position_rms", None)
        worst = max((r["steady_position_rms_m"] for r in good), default=0.0)
        if threshold and worst < 0.5 * threshold:
            axes[0].set_title(f"every run below the success threshold ({threshold * 1e3:g} mm)", fontsize=9)
        elif threshold:
            axes[0].axvline(threshold * 1e3, color="r", ls="--", lw=1,
                            label=f"success threshold {threshold * 1e3:g} mm")
            axes[0].legend(fontsize=8)
        for ax in axes:
            ax.set_ylabel("runs")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        fig.suptitle(f"{study.name}: error distributions ({len(good)} of {len(rows)} runs did not diverge)")
        fig.tight_layout()
        save_figure(fig, folder / "error_distributions.png")
        written.append("error_distributions.png")

        names = variables(study)
        if names and rows:
            save_figure(metric_figure(rows, study), folder / "metric_vs_variables.png")
            written.append("metric_vs_variables.png")
            fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.8), squeeze=False)
            for ax, var in zip(axes[0], names):
                x = np.array([r[var] for r in rows], dtype=float)
                ok = np.array([success(r, study.success_position_rms) for r in rows], dtype=float)
                unique = np.unique(x)
                if len(unique) <= 8:
                    centers = unique
                    rate = [ok[x == e].mean() for e in unique]
                else:
                    edges = np.linspace(x.min(), x.max(), 7)
                    idx = np.clip(np.digitize(x, edges[1:-1]), 0, len(edges) - 2)
                    centers = 0.5 * (edges[:-1] + edges[1:])
                    rate = [ok[idx == i].mean() if np.any(idx == i) else np.nan for i in range(len(centers))]
                ax.plot(centers, rate, "o-")
                ax.set_ylim(-0.05, 1.05)
                ax.set_xlabel(var)
                ax.set_ylabel(f"success rate (RMS < {study.success_position_rms * 1e3:g} mm)")
                ax.grid(alpha=0.3)
            fig.suptitle(f"{study.name}: success rate against the swept variables")
            fig.tight_layout()
            save_figure(fig, folder / "success_rate.png")
            written.append("success_rate.png")
        if 2 <= len(study.grid) <= 3 and rows:
            save_figure(heatmap_figure(rows, study), folder / "heatmap.png")
            written.append("heatmap.png")
    return written

