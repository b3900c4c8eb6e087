"""drake_anc: the adaptive neural-network task-space controller of Cheng, Hou
and Tan (ICRA 2008) for robot arms with uncertain kinematics and dynamics, as
a Drake systems-framework diagram.

The public API: ``load_scenario``, ``resolve`` (every check; the only place
that raises), ``simulate`` (a ``RunResult``), ``build_closed_loop`` (the
Diagram, to run yourself), the blocks ``make_station`` and
``add_controller``, ``summary_metrics``.  Everything else
(``drake_anc.controller``, ``drake_anc.station``, ...) is importable too.
See README.md, "Use it as a library", and docs/architecture.md."""

from .version import __version__  # noqa: F401 - the package's version, one place

__all__ = [
    "Scenario", "ScenarioError", "load_scenario", "dump_scenario",
    "resolve", "ResolvedScenario",
    "simulate", "simulate_closed_loop", "RunResult",
    "build_closed_loop", "add_controller", "make_station", "ClosedLoop",
    "summary_metrics",
]


def __getattr__(name):
    # Lazy: importing drake_anc stays cheap (no Drake systems until asked).
    if name in ("Scenario", "ScenarioError", "load_scenario", "dump_scenario"):
        from . import scenario
        return getattr(scenario, name)
    if name in ("simulate", "simulate_closed_loop", "RunResult"):
        from . import run
        return getattr(run, name)
    if name in ("build_closed_loop", "add_controller", "ClosedLoop"):
        from . import closed_loop
        return getattr(closed_loop, name)
    if name in ("resolve", "ResolvedScenario"):
        from . import resolution
        return getattr(resolution, name)
    if name == "make_station":
        from . import station
        return station.make_station
    if name == "summary_metrics":
        from .outputs.metrics import summary_metrics
        return summary_metrics
    raise AttributeError(f"module 'drake_anc' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
