"""``benchmarks/README.md``: the benchmark tables rendered from ``results.json``.

``make bench`` (``benchmarks/run.py``) calls :func:`write_readme` right after it
has written ``results.json``; the prose (what the figures mean, the read floor,
the float32 trial, the noise of the VM) is the hand-written template
``README.template.md``, whose ``{{ name }}`` lines become the tables of
:func:`tables`. ``float32_trial.json`` and ``optimizer_agreement.json``, written
by their own scripts, are rendered too when present.

Also a script: ``python benchmarks/report.py`` renders the README from the
committed JSON files without running anything.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(HERE.parent))

from critique.atomic import write_text  # noqa: E402
from critique.report import fill_template, markdown_table  # noqa: E402

__all__ = ["BATTLE_TARGETS", "render", "tables", "write_readme"]

BATTLE_TARGETS = {"steps_per_s_batch_1": 25_000, "steps_per_s_batch_1024": 500_000,
                  "simulate_steps_per_s_batch_256": 3 * 57_160, "env_step_ms": 0.1,
                  "import_s": 0.5}
"""The battle simulator's targets (at least / at most) for the compiled engine
(``simulate`` at batch 256: three times the numpy engine's 57,160 battle-steps/s)."""


def _verdict(value: float, target: float | None, unit: str = "", at_most: bool = True) -> str:
    if target is None:
        return ""
    ok = value <= target if at_most else value >= target
    bound = "<=" if at_most else ">="
    return f"{bound} {target:,g}{unit}: " + ("met" if ok else "**not met**")


def _core(core: dict[str, Any]) -> str:
    t = core.get("targets", {})
    ms = 1000.0
    rows = [
        ("one value-and-gradient of `combined_objective` at `theta = 0` (all importance "
         "weights equal)",
         f"{core['value_and_grad_s'] * ms:.1f} ms ({core['value_and_grad_in_feature_passes']:.1f} "
         f"feature passes of {core['one_feature_pass_s'] * ms:.2f} ms)",
         _verdict(core["value_and_grad_s"] * ms, t["value_and_grad_s"] * ms if "value_and_grad_s"
                  in t else None, " ms")),
        ("the same at the cold fit's optimum (weights collapsed)",
         f"{core['value_and_grad_at_cold_fit_optimum_s'] * ms:.1f} ms", ""),
        ("one pass of the logits over the features (compiled)",
         f"{core['one_feature_pass_s'] * ms:.2f} ms", ""),
        ("the same with numpy's BLAS matrix-vector product",
         f"{core['one_feature_pass_blas_s'] * ms:.2f} ms", ""),
        ("reading the features once and nothing else (a compiled sum)",
         f"{core['one_feature_read_s'] * ms:.2f} ms", ""),
        ("one cold `fit` at lambda = 0.5",
         f"{core['cold_fit_s']:.2f} s ({core['cold_fit_iterations']} iterations, "
         f"{core['cold_fit_evaluations']} evaluations)",
         _verdict(core["cold_fit_s"], t.get("cold_fit_s"), " s")),
        ("the cold fit's evaluations times that read (the read floor)",
         f"{core['cold_fit_read_floor_s']:.2f} s", ""),
        ("sweep over the 11 lambdas, warm-started",
         f"{core['sweep_11_lambdas_s']:.2f} s ({core['sweep_iterations']} iterations)",
         _verdict(core["sweep_11_lambdas_s"], t.get("sweep_11_lambdas_s"), " s")),
    ]
    blas = core.get("blas_threads")
    if blas:  # the A/B of critique.threads.one_blas_thread
        default = ", ".join(str(n) for n in blas["default_blas_threads"])
        rows += [("the cold fit with one BLAS thread (the package's limit inside every fit)",
                  f"{blas['cold_fit_one_blas_thread_s']:.2f} s", ""),
                 (f"the same at BLAS's default threads ({default}), the limit lifted",
                  f"{blas['cold_fit_default_blas_threads_s']:.2f} s", ""),
                 ("entering and leaving the limit once",
                  f"{blas['enter_limit_s'] * 1e6:.0f} µs", "")]
    return markdown_table(("measurement (median)", "measured", "target"), rows)


def _estimators(core: dict[str, Any]) -> str:
    e = core.get("estimators")
    if not e:
        return "(not measured: run `make bench`)"
    rows = [(f"`{u}`", f"{r['cold_fit_s']:.2f} s", f"{r['cold_fit_iterations']} / "
             f"{r['cold_fit_evaluations']}", f"{r['cold_fit_ess']:.2f}",
             f"{r['sweep_11_lambdas_s']:.2f} s", f"{r['sweep_iterations']}")
            for u, r in e.items()]
    return markdown_table(("utility", "cold fit (median)", "iterations / evaluations",
                           "ESS at its optimum", "sweep of 11 lambdas (median)",
                           "sweep iterations"), rows)


def _workload(core: dict[str, Any]) -> str:
    w = core["workload"]
    return (f"{w['trajectories']} trajectories, {w['decisions']:,} decisions, A = {w['actions']}, "
            f"d = {w['features']}, {w['feature_bytes'] / 1e6:.0f} MB of features, "
            f"{w['critique_states']} critique states")


def _battle(b: dict[str, Any], peer: dict[str, Any] | None = None) -> str:
    steps = "battle-steps/s"

    def again(key: str, what: str, unit: str, fmt: str, at_most: bool) -> list[tuple]:
        """The same loop measured again in the peer's rounds of the same run."""
        if not peer or "rounds_detail" not in peer:
            return []
        measured = peer["rounds_detail"][f"ours_{key}"]
        mid = statistics.median(measured)
        return [(f"{what}, again in the same run's {len(measured)} peer rounds (median, range)",
                 f"{mid:{fmt}}{unit} ({min(measured):{fmt}}-{max(measured):{fmt}})",
                 _verdict(mid, BATTLE_TARGETS[key], unit, at_most=at_most))]

    rows = [(f"{steps}, batch 1", f"{b['steps_per_s_batch_1']:,.0f}",
             _verdict(b["steps_per_s_batch_1"], BATTLE_TARGETS["steps_per_s_batch_1"],
                      at_most=False)),
            *again("steps_per_s_batch_1", f"{steps}, batch 1", "", ",.0f", False),
            (f"{steps}, batch 64", f"{b['steps_per_s_batch_64']:,.0f}", ""),
            (f"{steps}, batch 1024", f"{b['steps_per_s_batch_1024']:,.0f}",
             _verdict(b["steps_per_s_batch_1024"], BATTLE_TARGETS["steps_per_s_batch_1024"],
                      at_most=False)),
            ("engine alone (no features), batch 1024",
             f"{b['engine_only_steps_per_s_batch_1024']:,.0f}", ""),
            ("`simulate` (uniform policy, sampling, bookkeeping), batch 256",
             f"{b['simulate_steps_per_s_batch_256']:,.0f}",
             _verdict(b["simulate_steps_per_s_batch_256"],
                      BATTLE_TARGETS["simulate_steps_per_s_batch_256"], at_most=False)),
            ("one `BattleEnv.step`", f"{b['env_step_ms']:.2f} ms",
             _verdict(b["env_step_ms"], BATTLE_TARGETS["env_step_ms"], " ms")),
            *again("env_step_ms", "one `BattleEnv.step`", " ms", ".2f", True)]
    if "import_s" in b:  # measured since numba and Gymnasium are imported on first use
        rows += [("`import critique.battle` (with numpy), fresh process", f"{b['import_s']:.2f} s",
                  _verdict(b["import_s"], BATTLE_TARGETS["import_s"], " s")),
                 ("import and the first `simulate` of one battle (cached kernels)",
                  f"{b['first_battle_s']:.2f} s", "")]
    if "compile_s" in b:  # the first step and features call, empty numba cache, then cached
        rows += [("first step and features call, empty numba cache (compilation)",
                  f"{b['compile_s']:.2f} s", ""),
                 ("the same in the next process (loaded from the cache)",
                  f"{b['cached_load_s']:.2f} s", "")]
    if "event_cycles_per_step" in b:
        rows += [("work of one battle-step: event cycles, unit actions, hits (means)",
                  f"{b['event_cycles_per_step']:.2f}, {b['unit_actions_per_step']:.2f}, "
                  f"{b['hits_per_step']:.2f}", "")]
    return markdown_table(("measurement", "measured", "target"), rows)


SMAX_PLANNED = {"batch_1": "14,000-25,000", "batch_1024": "17,000-19,000"}
"""SMAX's env-steps/s on this machine, one core, when the compiled engine was planned
(the fallback when ``bench_peer`` did not run)."""


def _peer(p: dict[str, Any] | None, b: dict[str, Any]) -> str:
    if not p or p.get("peer") == "not run":
        why = f" ({p['reason']})" if p else ""
        rows = [(f"battle-steps/s, batch {n}", f"{b[f'steps_per_s_batch_{n}']:,.0f}",
                 SMAX_PLANNED[f"batch_{n}"] + " (earlier run)", "") for n in (1, 1024)]
        return (f"SMAX did not run{why}.\n\n"
                + markdown_table(("measurement", "ours", "SMAX", "ours / SMAX"), rows))
    rounds = p["rounds_detail"]

    def cell(key: str, fmt: str) -> str:
        lo, hi = min(rounds[key]), max(rounds[key])
        return f"{p[key]:{fmt}} ({lo:{fmt}}-{hi:{fmt}})"

    rows = [(f"steps/s, batch {n} (SMAX: one compiled scan)",
             cell(f"ours_steps_per_s_batch_{n}", ",.0f"),
             cell(f"smax_steps_per_s_batch_{n}", ",.0f"),
             f"{p[f'ratio_batch_{n}']:.2f}") for n in (1, 1024)]
    rows.append(("one step of one battle from Python (ours: `BattleEnv.step`)",
                 cell("ours_env_step_ms", ".3f") + " ms", cell("smax_env_step_ms", ".3f") + " ms",
                 f"{p['ratio_env_step']:.2f} (SMAX's time / ours)"))
    load = max(rounds["smax_cpu_per_wall"])
    return (f"{p['peer']}, JAX {p['jax']}; the median of {p['rounds']} alternating rounds "
            f"(their range in brackets) and the median of the rounds' ratios. SMAX's process, "
            f"pinned to one CPU, used at most {load:.2f} CPU-seconds per wall-second of what was "
            f"timed.\n\n"
            + markdown_table(("measurement", "ours", "SMAX", "ours / SMAX"), rows))


def _experiments(e: dict[str, Any]) -> str:
    t = e.get("targets", {})
    names = {"table1_quick": ("`python -m critique table1 --quick --workers 2`",
                              t.get("table1_quick_s")),
             "rl_500_episodes_one_core": ("pure RL for 500 episodes (one run, one core)", None),
             "table1_full": ("`python -m critique table1 --workers 2` (full: 5 runs, "
                             "100 episodes, 500-episode RL)", t.get("table1_full_s"))}
    rows = []
    for key, (label, target) in names.items():
        if key in e:
            r = e[key]
            minutes = f" ({r['wall_s'] / 60:.1f} min)" if r["wall_s"] > 120 else ""
            rows.append((label, f"{r['wall_s']:.1f} s{minutes}",
                         f"{r['fits']:,}", f"{r['fits_per_s']:.1f}",
                         _verdict(r["wall_s"], target, " s")))
    c = e.get("collection_one_core")
    if c:
        rows.append((f"{c['user']}'s critique collection ({c['labels']} labels, {c['stages']} "
                     "stages, one core)", f"{c['wall_s']:.1f} s", f"{c['fits']:,}",
                     f"{c['fits_per_s']:.1f}",
                     _verdict(c["wall_s"], t.get("collection_s"), " s")))
    if "table1_full" not in e:
        rows.append(("full Table 1", "not run (`make bench-full` runs it)", "", "", ""))
    table = markdown_table(("measurement", "wall time", "fits", "fits/s", "target"), rows)
    if not c:
        return table + "\n\n(The critique collection was not measured in this run.)"
    fits = c["select_s"] - c["evaluate_s"]
    phases = (f"The collection's time by phase: select {c['select_s']:.1f} s (fits and critique "
              f"losses {fits:.1f} s, validation battles {c['evaluate_s']:.1f} s), practice battles "
              f"{c['practice_stage_s']:.1f} s, critique stages (a recorded battle and the "
              f"simulated user's labels) {c['critique_stage_s']:.1f} s.")
    return table + "\n\n" + phases


def _float32(trial: dict[str, Any] | None) -> str:
    if not trial:
        return "(`float32_trial.json` is missing: run `benchmarks/float32_trial.py`.)"
    rows = []
    for i, r in enumerate(trial["rounds"]):
        for dtype in ("float64", "float32"):
            x = r[dtype]
            rows.append((i + 1, dtype, f"{x['read_s'] * 1000:.2f} ms",
                         f"{x['logit_pass_s'] * 1000:.2f} ms", f"{x['cold_fit_s']:.2f} s",
                         x["iterations"], x["evaluations"], f"{x['value']:.6f}"))
    s = trial["summary"]
    return (markdown_table(("round", "features", "read", "logit pass", "cold fit", "iterations",
                            "evaluations", "J_lambda"), rows)
            + f"\n\n`J_lambda` differs by {abs(s['value_difference']):.1e}, `theta` by at most "
              f"{s['theta_max_abs_difference']:.1e}.")


def _agreement(a: dict[str, Any] | None) -> str:
    if not a:
        return "(`optimizer_agreement.json` is missing: run `benchmarks/optimizer_agreement.py`.)"
    rows = []
    for key, label in (("consistent", "labels that agree with a hidden linear scorer"),
                       ("random_labels", "labels drawn at random")):
        r = a[key]
        rows.append((label, r["sets"], r["agree"], r["ccp_lower"], r["fit_lower"],
                     len(r.get("not_converged_sets", []))))
    return markdown_table(("label sets", "sets", "same loss", "CCP lower", "`fit` lower",
                           "L-BFGS-B not converged"), rows)


WIDGET_PARTS = (
    ("learn_turnaround", "turnaround: the click on Learn to the new policy shown"),
    ("practice_battles", "practice battles (10 per stage)"),
    ("fits", "fits (11 lambdas)"),
    ("validation_battles", "validation battles (11 x 20)"),
    ("critique_stage", "the person's labels into `C`"),
    ("run_stage_rest", "the rest of `run_stage`"),
    ("next_battle", "the next battle to critique"),
    ("drawing", "drawing the new frame and the history"),
    ("recording", "recording the timings"),
    ("save", "saving the session (after the policy is shown)"))


def _widget(w: dict[str, Any] | None) -> str:
    if not w:
        return "(not measured: run `make bench`)"
    target = w.get("targets", {}).get("learn_turnaround_median_s")
    rows = [(label, f"{w[f'{key}_median_s']:.3f} s",
             _verdict(w[f"{key}_median_s"], target, " s") if key == "learn_turnaround" else "")
            for key, label in WIDGET_PARTS if f"{key}_median_s" in w]
    return markdown_table(("part (median over the session's Learn clicks)", "time", "target"),
                          rows)


def tables(results: dict[str, Any], float32: dict[str, Any] | None = None,
           agreement: dict[str, Any] | None = None) -> dict[str, str]:
    """Every table of the README, by placeholder name."""
    core = results["bench_core"]
    cpu = results.get("cpu")  # absent from runs before the CPU was recorded
    where = results["machine"]
    if cpu:
        parts = [f"numba target {cpu['numba_target']}" if cpu.get("numba_target") else "",
                 ", ".join(cpu.get("blas") or [])]
        where = f"{cpu['cpu']} ({', '.join(p for p in parts if p) or 'no details'})"
    machine = (f"Python {results['python']}, numpy {results['numpy']}, {where}, "
               f"{results['cpus']} CPUs, {results['threads']} BLAS thread")
    return {"machine": machine, "core_workload": _workload(core), "core": _core(core),
            "core_estimators": _estimators(core),
            "battle": _battle(results["bench_battle"], results.get("bench_peer")),
            "peer": _peer(results.get("bench_peer"), results["bench_battle"]),
            "experiments": _experiments(results["bench_experiments"]),
            "widget": _widget(results.get("bench_widget")),
            "float32": _float32(float32), "agreement": _agreement(agreement)}


def render(results: dict[str, Any], float32: dict[str, Any] | None = None,
           agreement: dict[str, Any] | None = None,
           template: str | Path = HERE / "README.template.md") -> str:
    """``benchmarks/README.md`` from ``results`` (``results.json``) and the template."""
    return fill_template(Path(template).read_text(), tables(results, float32, agreement))


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def write_readme(folder: str | Path = HERE) -> Path:
    """Render ``<folder>/README.md`` from the JSON files of ``folder``.

    Raises:
        ValueError: if ``<folder>/results.json`` is missing.
    """
    folder = Path(folder)
    results = _load(folder / "results.json")
    if results is None:
        raise ValueError(f"folder: {folder / 'results.json'} is missing (run `make bench`)")
    text = render(results, _load(folder / "float32_trial.json"),
                  _load(folder / "optimizer_agreement.json"), HERE / "README.template.md")
    return write_text(folder / "README.md", text)


if __name__ == "__main__":
    print(f"written {write_readme().relative_to(HERE.parent)}")
