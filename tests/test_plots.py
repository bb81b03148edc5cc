import warnings

import matplotlib.pyplot as plt
import pytest

from critique.plots import save_figure
from tests.helpers import stability_history


def test_save_figure_is_deterministic_and_atomic(tmp_path):
    def draw():
        fig, ax = plt.subplots()
        ax.plot([0, 1, 2], [1, 0, 1])
        return fig

    a = save_figure(draw(), "curve", tmp_path / "a")
    b = save_figure(draw(), "curve", tmp_path / "b")
    assert [p.name for p in a] == ["curve.png", "curve.svg"]
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b, strict=True))
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["curve.png", "curve.svg"]
    plt.close("all")


@pytest.mark.parametrize("name", ["", "../x", "a b", "fig.png"])
def test_save_figure_rejects_bad_names(tmp_path, name):
    with pytest.raises(ValueError, match="plain file stem"):
        save_figure(plt.figure(), name, tmp_path)
    plt.close("all")


def test_the_conjecture_plots_draw_one_line_per_series_in_its_colour():
    import matplotlib.colors as mcolors
    import pandas as pd

    from critique.plots import (
        OPTION_COLOURS,
        UTILITY_COLOURS,
        plot_estimators,
        plot_option_differences,
    )

    def colours(ax):
        return [mcolors.to_hex(line.get_color()) for line in ax.get_lines()]

    comparison = pd.DataFrame([
        {"option": o, "map": m, "episodes": e, "mean": 1.0, "ci_low": 0.0, "ci_high": 2.0}
        for o in ("selection=stable", "utility=pois") for m in ("both maps", "map1")
        for e in (10, 20)])
    _, axes = plt.subplots(1, 2)
    plot_option_differences(comparison, axes)
    for ax in axes:  # two options and the zero line
        assert colours(ax)[:2] == [mcolors.to_hex(OPTION_COLOURS[o])
                                   for o in ("selection=stable", "utility=pois")]
        assert len(ax.get_lines()) == 3
    assert [ax.get_title() for ax in axes] == ["both maps", "map1"]
    cells = pd.DataFrame([{"utility": u, "map": m, "episodes": e, "mean": 0.0,
                           "ci_low": -1.0, "ci_high": 1.0}
                          for u in ("paper", "truncated") for m in ("map1", "map2")
                          for e in (10, 20)])
    runs = pd.DataFrame([{"utility": u, "episodes": e, "ess": 1.0 + e}
                         for u in ("paper", "truncated") for e in (10, 20)])
    history = pd.DataFrame({"selection": ["best", "best", "stable"], "episodes": [10, 20, 10],
                            "ess[paper]": [1.0, 2.0, 9.0], "ess[truncated]": [3.0, 4.0, 9.0]})
    _, axes = plt.subplots(1, 3)
    plot_estimators(cells, runs, history, {"map1": -7.4, "map2": 12.1}, axes)
    assert axes[0].get_lines()[-1].get_ydata()[0] == -7.4  # the paper's value
    band = axes[0].collections[0].get_paths()[0].vertices[:, 1]  # each utility's 95% CI
    assert len(axes[0].collections) == 2 and band.min() == -1.0 and band.max() == 1.0
    assert len(axes[2].get_lines()) == 4  # pure RL and combined, per utility
    combined = axes[2].get_lines()[2]
    assert list(combined.get_ydata()) == [1.0, 2.0]  # the "best" selection only
    assert colours(axes[2]) == [mcolors.to_hex(UTILITY_COLOURS[u])
                                for u in ("paper", "truncated")] * 2
    plt.close("all")


def test_the_reaction_effect_plot_draws_each_system_and_names_a_missing_strength():
    import matplotlib.colors as mcolors
    import pandas as pd

    from critique.plots import SYSTEM_COLOURS, plot_reaction_effect

    reactions = pd.DataFrame({"strength": [1.0] * 4,
                              "system": ["supervised"] * 2 + ["combined"] * 2,
                              "stage": [1, 2, 1, 2], "frustration": [0.0, 0.5, 0.0, 0.25]})
    effect = pd.DataFrame({"strength": [0.0, 1.0, 0.0, 1.0, 1.0],
                           "system": ["supervised", "supervised", "combined", "combined",
                                      "combined, stable"],  # one strength only, as in 07
                           "labels": [30.0, 20.0, 25.0, 15.0, 14.0],
                           "labels_ci_low": [28.0, 17.0, 24.0, 14.0, 12.0],
                           "labels_ci_high": [33.0, 22.0, 26.0, 15.5, 16.0]})
    _, axes = plt.subplots(1, 2)
    with warnings.catch_warnings():  # a notebook cell must not write to stderr
        warnings.simplefilter("error")
        plot_reaction_effect(reactions, effect, 1.0, axes)
    left = axes[0].get_lines()
    right = [c.lines[0] for c in axes[1].containers]  # the means, with their 95% CIs
    assert [list(line.get_ydata()) for line in left] == [[0.0, 0.5], [0.0, 0.25]]
    assert [list(line.get_ydata()) for line in right] == [[30.0, 20.0], [25.0, 15.0], [14.0]]
    bars = [[tuple(seg[:, 1]) for seg in c.lines[2][0].get_segments()]
            for c in axes[1].containers]
    assert bars == [[(28.0, 33.0), (17.0, 22.0)], [(24.0, 26.0), (14.0, 15.5)], [(12.0, 16.0)]]
    assert [mcolors.to_hex(line.get_color()) for line in right] == [
        mcolors.to_hex(SYSTEM_COLOURS[s]) for s in ("supervised", "combined", "combined, stable")]
    # the systems' bars side by side at each strength, centred on it
    assert [list(line.get_xdata()) for line in right] == [
        [pytest.approx(-0.01), pytest.approx(0.99)], [0.0, 1.0], [pytest.approx(1.01)]]
    with pytest.raises(ValueError, match=r"strength: no critique stage ran at 0.5"):
        plot_reaction_effect(reactions, effect, 0.5, axes)
    plt.close("all")


def test_the_reaction_grid_draws_the_systems_in_one_order_side_by_side():
    import pandas as pd

    from critique.plots import plot_reaction_grid

    rows = [("combined, pdis", 0.0, 0.9), ("supervised", 0.0, 0.8), ("combined", 0.0, 0.7),
            ("supervised", 1.0, 0.6), ("combined, pdis", 1.0, 0.5), ("combined", 1.0, 0.4)]
    levels = pd.DataFrame([{"map": "both maps", "system": system, "strength": strength,
                            "mean": mean, "ci_low": mean - 0.1, "ci_high": mean + 0.1,
                            "level": 50.0} for system, strength, mean in rows])
    ax = plot_reaction_grid(levels)
    lines = [c.lines[0] for c in ax.containers]
    assert [c.get_label() for c in ax.containers] == ["supervised", "combined",
                                                      "combined, pdis"]
    assert [list(line.get_ydata()) for line in lines] == [[0.8, 0.6], [0.7, 0.4], [0.9, 0.5]]
    assert [list(line.get_xdata()) for line in lines] == [
        [pytest.approx(-0.01), pytest.approx(0.99)], [0.0, 1.0],
        [pytest.approx(0.01), pytest.approx(1.01)]]
    with pytest.raises(ValueError, match=r"system: \['combined, greedy'\] not among"):
        plot_reaction_grid(levels.assign(system="combined, greedy"))
    plt.close("all")


def test_the_stability_plots_draw_every_user_and_every_compared_stage():
    import pandas as pd

    from critique.plots import plot_lambda_choice, plot_stability

    history = stability_history()
    candidates = pd.DataFrame({"stage": [1, 1, 2, 2], "lambda": [0.0, 1.0, 0.0, 1.0],
                               "value": [1.0, -5.0, 2.0, -6.0]})
    _, axes = plt.subplots(1, 2)
    plot_lambda_choice(history, candidates, axes, every=2)
    assert [list(line.get_ydata()) for line in axes[0].get_lines()] == [[0.2, 0.8], [0.0, 0.6]]
    assert [list(line.get_ydata()) for line in axes[1].get_lines()] == [[1.0, -5.0]]  # stage 1
    ax = plot_stability(history)
    assert len(ax.collections[0].get_offsets()) == 3  # the stage without critiques is out
    plt.close("all")


def test_the_forest_plot_puts_each_level_on_its_row_and_offsets_each_group():
    import numpy as np
    import pandas as pd

    from critique.plots import plot_forest

    summary = pd.DataFrame({"method": ["b", "a", "b", "a"], "noise": [0.0, 0.0, 0.2, 0.2],
                            "mean": [1.0, 2.0, 3.0, 4.0], "ci_low": [0.0, 1.0, 2.0, 3.0],
                            "ci_high": [2.0, 3.0, 4.0, 5.0]})
    ax = plot_forest(summary, "method", group="noise", order=["a", "b"])
    points = [line for line in ax.get_lines() if line.get_marker() == "o"]
    assert [list(p.get_xdata()) for p in points] == [[2.0, 1.0], [4.0, 3.0]]
    np.testing.assert_allclose([list(p.get_ydata()) for p in points], [[0, 1], [0.15, 1.15]])
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["noise 0.0", "noise 0.2"]
    with pytest.raises(ValueError, match=r"no column\(s\) \['ci_high'\]"):
        plot_forest(summary.drop(columns="ci_high"), "method")
    with pytest.raises(ValueError, match=r"order: leaves out the level\(s\) \['b'\]"):
        plot_forest(summary, "method", group="noise", order=["a"])
    with pytest.raises(ValueError, match=r"a level of 'method' occurs twice"):
        plot_forest(summary, "method")  # two noise levels, no group to keep them apart
    plt.close("all")


def test_the_reference_bars_draw_a_bar_per_map_and_policy_and_the_papers_lines():
    import pandas as pd

    from critique.plots import plot_reference_scores

    reference = pd.DataFrame([{"map": m, "policy": p, "mean": v, "ci_low": v - 1,
                               "ci_high": v + 1}
                              for m, off in (("map1", 0.0), ("map2", 10.0))
                              for p, v in (("random", -200.0 + off), ("focus_fire", 50.0 + off))])
    ax = plot_reference_scores(reference, {"map1": -230.9, "map2": -210.9})
    assert [b.get_height() for b in ax.patches] == [-200.0, 50.0, -190.0, 60.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["random", "focus_fire"]
    dotted = [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert dotted == [-230.9, -210.9]
    with pytest.raises(ValueError, match=r"map 'map2' has no row for policy\(s\) \['random'\]"):
        plot_reference_scores(reference.drop(index=2))
    plt.close("all")


def test_the_mass_curves_draw_each_method_against_p_single_and_against_noise():
    import pandas as pd

    from critique.plots import plot_mass_curves

    summary = pd.DataFrame([{"p_single": p, "noise": n, "method": m, "mean": 0.9 - p / 10 - n,
                             "ci_low": 0.8 - n, "ci_high": 1.0 - n}
                            for p in (0.0, 1.0) for n in (0.0, 0.2) for m in ("naive", "all")])
    _, axes = plt.subplots(1, 2)
    plot_mass_curves(summary, axes)
    left = [list(line.get_xdata()) for line in axes[0].get_lines() if line.get_marker() == "o"]
    right = [list(line.get_xdata()) for line in axes[1].get_lines() if line.get_marker() == "o"]
    assert left == [[0.0, 1.0]] * 2 and right == [[0.0, 0.2]] * 2  # one line per method
    assert axes[1].get_title() == "p_single = 1.0: noise"
    with pytest.raises(ValueError, match=r"no column\(s\) \['noise'\]"):
        plot_mass_curves(summary.drop(columns="noise"), axes)
    plt.close("all")


def test_the_score_grid_draws_a_heat_map_per_panel_on_one_scale():
    import pandas as pd

    from critique.plots import plot_score_grid

    summary = pd.DataFrame([{"true": t, "p": p, "m": m, "mean": 10.0 * t + p + m,
                             "ci_low": 0.0, "ci_high": 4.0}
                            for t in (0, 1) for p in (0.0, 0.1) for m in (0.0, 0.1, 0.2)])
    fig = plot_score_grid(summary, "true", "p", "m")
    panels = [ax for ax in fig.axes if ax.get_images()]
    assert [ax.get_title() for ax in panels] == ["true 0", "true 1"]
    assert [ax.get_images()[0].get_array().shape for ax in panels] == [(2, 3), (2, 3)]
    assert {ax.get_images()[0].get_clim() for ax in panels} == {(0.0, summary["mean"].max())}
    assert panels[0].texts[0].get_text() == "0\n±2"  # the mean and the half-width
    plt.close("all")


def test_the_premise_plots_draw_a_series_per_map():
    import numpy as np
    import pandas as pd

    from critique.expert import PremiseCheck
    from critique.plots import plot_set_sizes, plot_tolerance_sweep

    sizes = np.array([0, 80, 15, 5, 0, 0, 0, 0, 0, 0, 0])
    checks = [PremiseCheck(m, 200, (1.0, 0.0, 2.0), (0.5, -0.5, 1.5), (-0.5, -1.0, 0.0), sizes)
              for m in ("map1", "map2")]
    ax = plot_set_sizes(checks, 0.05)
    assert len(ax.patches) == 20 and ax.patches[0].get_height() == 0.8
    sweep = pd.DataFrame([{"map": m, "tolerance": t, "gap": -t, "gap_low": -t - 1,
                           "gap_high": -t + 1, "share_ties": t} for m in ("map1", "map2")
                          for t in (0.0, 0.1)])
    _, axes = plt.subplots(1, 2)
    plot_tolerance_sweep(sweep, 0.05, axes, gap_limit=-7.0)
    assert len(axes[1].get_lines()) == 3  # two maps and the chosen tolerance
    flat = [line.get_ydata()[0] for line in axes[0].get_lines()
            if len(set(line.get_ydata())) == 1 and line.get_linestyle() == ":"]
    assert flat == [-7.0]  # the premise's limit
    assert len(axes[0].containers) == 2  # the gap with its error bars, per map
    plt.close("all")


def test_the_step_weights_plot_draws_both_stages_and_the_reward_share():
    import pandas as pd

    from critique.plots import plot_step_weights

    rows = [{"map": m, "run": r, "stage": st, "episodes": 10 * st, "step": t,
             "ess": 10.0 / (t + 1) / st, "reward_share": 0.25}
            for m in ("map1", "map2") for r in (0, 1) for st in (1, 2) for t in range(4)]
    _, axes = plt.subplots(1, 2)
    with warnings.catch_warnings():  # a notebook cell must not write to stderr
        warnings.simplefilter("error")
        plot_step_weights(pd.DataFrame(rows), 5.0, axes)
    lines = axes[0].get_lines()
    assert [list(line.get_ydata()) for line in lines[:2]] == [
        [10.0, 5.0, 10 / 3, 2.5], [5.0, 2.5, 5 / 3, 1.25]]
    assert list(lines[2].get_ydata()) == [5.0, 5.0]  # the floor
    twin = next(a for a in axes[0].figure.axes if a not in axes)
    assert list(twin.get_lines()[0].get_ydata()) == [0.25, 0.5, 0.75, 1.0]
    plt.close("all")
