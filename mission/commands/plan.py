"""`avops plan`: plan a flight-time table (routes, task times, departures) and print or write the plan."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from logs import limits
from logs.files import atomic_write, check_output, require_regular
from mission.cliapp import app, check_number
from planner.plan import meta_names
from planner import Formulation, FuzzyMethod, Objective, Plan, Planner, Problem, Progress, Settings, Solver, solve


def _alphas(text: str) -> list[float]:
    try:
        values = [float(a) for a in text.split(",") if a.strip()]
    except ValueError as exc:
        raise typer.BadParameter(f"expected comma-separated numbers in [0, 1], found {text!r}",
                                 param_hint="--alpha-sweep") from exc
    if not values or any(not (0.0 <= a <= 1.0) for a in values):
        raise typer.BadParameter(f"expected comma-separated numbers in [0, 1], found {text!r}",
                                 param_hint="--alpha-sweep")
    return values


def _fmt(t: float) -> str:
    return f"{t:.4g}" if abs(t) < 1e4 else f"{t:.6g}"


def _labels(problem: Problem, key: str, count: int) -> list[str]:
    # the table's meta names vehicles and targets (avops times writes them); numbers (1-based) otherwise
    names = meta_names(problem.meta, key)
    return names if names is not None and len(names) == count else [str(k + 1) for k in range(count)]


def _print_plan(console: Console, problem: Problem, plan: Plan) -> None:
    vname = _labels(problem, "vehicles", problem.n_vehicles)
    tname = _labels(problem, "targets", problem.n_targets)
    console.print(f"[bold]{problem.source}[/bold]: {problem.n_targets} targets, {problem.n_vehicles} vehicles, "
                  f"{plan.objective_name} objective, fuzzy {plan.fuzzy}"
                  + (f" (alpha {plan.alpha:g})" if plan.alpha is not None else ""))
    routes = Table(title="Vehicle routes", title_justify="left")
    for name in ("vehicle", "departs", "visits (task target @ time)", "end"):
        routes.add_column(name)
    delays = {d.vehicle: d.delay for d in plan.departures}
    for r in plan.routes:
        visits = ", ".join(f"{v.task.label} {tname[v.target]} @ {_fmt(v.time)}" for v in r.visits) or "-"
        routes.add_row(vname[r.vehicle], f"+{_fmt(delays.get(r.vehicle, 0.0))}", visits, r.end.value)
    console.print(routes)
    tasks = Table(title="Task times", title_justify="left")
    for name in ("target", "task", "vehicle", "time", "fuzzy [l, m, u]"):
        tasks.add_column(escape(name))  # rich would read "[l, m, u]" as markup and drop it
    for t in plan.tasks:
        tri = "" if t.time_fuzzy[0] == t.time_fuzzy[2] else "[" + ", ".join(_fmt(c) for c in t.time_fuzzy) + "]"
        tasks.add_row(tname[t.target], t.task.label, vname[t.vehicle], _fmt(t.time), tri)
    for d in plan.done:
        tasks.add_row(tname[d.target], d.task.label, "-" if d.vehicle is None else vname[d.vehicle],
                      _fmt(d.time), "done")
    console.print(tasks)
    gap = "unknown" if plan.solver.gap is None else f"{100 * plan.solver.gap:.3g} %"
    bound = "" if plan.solver.bound is None else f" (bound {plan.solver.bound:.6g})"
    console.print(f"objective ({plan.objective_name}) [bold]{plan.objective:.6g}[/bold], makespan "
                  f"{plan.makespan:.6g}, survivors {plan.survivors}; status {plan.status.value}, gap {gap}{bound}")
    m = plan.model
    if plan.planner != "milp":
        console.print(f"planner {plan.planner}: {plan.solver.seconds:.3f} s")
    else:
        console.print(f"model {m.formulation}: {m.binary} binary + {m.continuous} continuous variables, "
                      f"{m.equality} equality + {m.inequality} inequality rows; solver {plan.solver.name} "
                      f"{plan.solver.seconds:.3f} s")
    if plan.clock_s is not None:
        console.print(f"time 0 of this plan is mission time {plan.clock_s:g} s")
    for note in plan.notes:
        console.print(f"note: {note}")


@app.command("plan")
def plan_command(
    table: Path = typer.Argument(..., metavar="TABLE", help="Flight-time table (JSON, see README 'File formats')."),
    objective: Objective = typer.Option(Objective.MAKESPAN, "--objective", help="What to optimise."),
    solver: Solver = typer.Option(Solver.CBC, "--solver", help="MILP solver (through CasADi)."),
    formulation: Formulation = typer.Option(Settings().formulation, "--formulation",
                                            help="MILP formulation (paper: the seed's model, the reference)."),
    fuzzy: Optional[FuzzyMethod] = typer.Option(None, "--fuzzy",
                                                help="How triangular times are used: expected (default) or robust."),
    alpha: Optional[float] = typer.Option(None, "--alpha",
                                          help="Possibility level of --fuzzy robust (0 widest cut, 1 modal)."),
    alpha_sweep: Optional[str] = typer.Option(None, "--alpha-sweep",
                                              help="Solve robust at each of A,B,.. and print makespan against alpha."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit",
                                               help="Wall seconds for the whole solve; the best plan found is "
                                                    "returned with its proven gap."),
    gap: Optional[float] = typer.Option(None, "--gap",
                                        help="Stop as soon as the proven relative gap is at most this (e.g. 0.01)."),
    planner: Planner = typer.Option(Planner.MILP, "--planner",
                                    help="Who plans: milp (proven optimal) or a baseline: local-search, greedy, "
                                         "auction (CBBA with precedence), genetic."),
    bound: bool = typer.Option(False, "--bound", help="Baselines: also run the MILP for its proven bound (the gap)."),
    seed: int = typer.Option(0, "--seed", min=0, metavar="<int>", help="Baselines: seed of their random choices."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the plan JSON to this file."),
    as_json: bool = typer.Option(False, "--json", help="Print only the plan JSON on stdout."),
) -> None:
    """Plan a flight-time table: the optimal assignment and schedule of classify, attack and verify tasks."""
    check_number("--alpha", alpha, 0.0, 1.0)
    check_number("--time-limit", time_limit, 0.0, above=True)
    check_number("--gap", gap, 0.0, 0.999)
    if alpha is not None and alpha_sweep is not None:
        raise typer.BadParameter("give either --alpha or --alpha-sweep, not both", param_hint="--alpha")
    if (alpha is not None or alpha_sweep is not None) and fuzzy == FuzzyMethod.EXPECTED:
        raise typer.BadParameter("--alpha and --alpha-sweep need --fuzzy robust", param_hint="--fuzzy")
    if fuzzy is None:
        fuzzy = FuzzyMethod.ROBUST if (alpha is not None or alpha_sweep is not None) else FuzzyMethod.EXPECTED
    require_regular(table, "TABLE")  # a FIFO would block the read, a device never end it
    if out is not None:
        check_output(out, table)
    problem = Problem.from_file(table)
    limits.check("targets", problem.n_targets, f"{table}: targets")
    limits.check("vehicles", problem.n_vehicles, f"{table}: vehicles")
    stdout = Console(highlight=False, soft_wrap=True)
    stderr = Console(stderr=True, highlight=False)
    base = dict(objective=objective, solver=solver, formulation=formulation.value, fuzzy=fuzzy, time_limit_s=time_limit,
                gap=gap, planner=planner, milp_bound=bound, seed=seed)

    if alpha_sweep is not None:
        rows = []
        for a in _alphas(alpha_sweep):
            with stderr.status(f"solving at alpha {a:g} with {solver.value} ..."):
                plan = solve(problem, Settings(alpha=a, **base))
            rows.append({"alpha": a, "makespan": plan.makespan, "objective": plan.objective,
                         "status": plan.status.value, "seconds": plan.solver.seconds})
        text = json.dumps({"table": str(table), "fuzzy": "robust", "sweep": rows}, indent=2)
        if out is not None:
            _write(out, text)
        if as_json:
            print(text)
            return
        sweep = Table(title=f"Robust makespan against alpha ({table})", title_justify="left")
        for name in ("alpha", "makespan", "objective", "status", "seconds"):
            sweep.add_column(name)
        for r in rows:
            sweep.add_row(f"{r['alpha']:g}", f"{r['makespan']:.6g}", f"{r['objective']:.6g}", r["status"],
                          f"{r['seconds']:.3f}")
        stdout.print(sweep)
        return

    settings = Settings(alpha=0.5 if alpha is None else alpha, **base)
    what = f"{problem.n_targets} targets x {problem.n_vehicles} vehicles, " + \
        (f"{solver.value} ({formulation.value})" if planner == Planner.MILP else planner.value)
    # The live line (a terminal only: rich draws nothing otherwise): the incumbent and the bound as they improve.
    with stderr.status(f"{what}: starting ...") as status:
        plan = solve(problem, settings, progress=lambda p: status.update(f"{what}: {_progress_text(p)}"))
    text = plan.to_json()
    if out is not None:
        _write(out, text)
    if as_json:
        print(text)
    else:
        _print_plan(stdout, problem, plan)


def _progress_text(p: Progress) -> str:
    inc = "none yet" if p.incumbent is None else f"{p.incumbent:.6g}"
    bound = f"{p.bound:.6g}" if math.isfinite(p.bound) else "-"
    gap = "" if p.gap is None else f" (gap {100 * p.gap:.3g} %)"
    return f"{p.elapsed_s:.1f} s, {p.phase}: incumbent {inc}, bound {bound}{gap}"


def _write(path: Path, text: str) -> None:
    atomic_write(path, text + "\n")  # OutputError (exit 2) when it cannot; an old plan stays whole

