"""The documents stay true: the README's tour runs, the generated documents equal what
their renderers make of the committed data, and nothing committed names a path of the
machine that made it or a file outside the repository."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from critique import report
from critique.plots import SavedPaths
from critique.reproduce import out_dir_for
from tests.helpers import absolute_paths

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
import report as bench_report  # noqa: E402  (benchmarks/report.py)

OUTSIDE = re.compile("|".join([r"\.\./" + "shared", "/work/" + "shared", "DESIGN" + r"\.md"]))


def tracked(*suffixes: str) -> list[Path]:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, check=True, capture_output=True,
                           text=True).stdout.split()
    return [ROOT / f for f in files if f.endswith(suffixes) and (ROOT / f).is_file()]


def python_blocks(markdown: str, section: str) -> list[str]:
    body = markdown.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, flags=re.DOTALL)


# --- the README -------------------------------------------------------------------------

def test_readme_is_at_most_10_kb():
    assert len((ROOT / "README.md").read_bytes()) <= 10_000


def test_readme_tour_runs(capsys):
    blocks = python_blocks((ROOT / "README.md").read_text(), "A five-minute tour")
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], "README.md tour", "exec"), namespace)
    out = capsys.readouterr().out
    assert "labels" in out and "best_value" in out
    assert len(namespace["session"].frame()) == 1
    assert namespace["critiques"].n_labels > 0


@pytest.mark.parametrize("name", ["README.md", "docs/battle.md", "docs/learning.md",
                                  "docs/results.md"])
def test_links_of_the_documents_exist(name):
    path = ROOT / name
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", path.read_text())
    assert targets
    for target in targets:
        if "://" not in target:
            assert (path.parent / target).exists(), f"{name}: {target}"


# --- generated documents are in step with their data ------------------------------------

def test_results_md_is_what_the_committed_csvs_render():
    expected = report.results_markdown(ROOT / "data" / "results",
                                       ROOT / "docs" / "results.template.md")
    assert (ROOT / "docs" / "results.md").read_text() == expected, "run make reproduce"


def test_battle_md_reference_block_is_what_the_csv_renders():
    text = (ROOT / "docs" / "battle.md").read_text()
    table = report.reference_scores_markdown(ROOT / "data" / "results")
    assert report.update_block(text, "reference_scores", table) == text
    assert table in text


def test_benchmarks_readme_is_what_results_json_renders():
    here = ROOT / "benchmarks"
    load = lambda name: json.loads((here / name).read_text())  # noqa: E731
    expected = bench_report.render(load("results.json"), load("float32_trial.json"),
                                   load("optimizer_agreement.json"))
    assert (here / "README.md").read_text() == expected, "run benchmarks/report.py"


def test_benchmarks_readme_says_when_the_peer_did_not_run():
    results = json.loads((ROOT / "benchmarks" / "results.json").read_text())
    rounds = {f"{side}_{k}": [1.0, 2.0, 4.0] for side in ("ours", "smax")
              for k in ("steps_per_s_batch_1", "steps_per_s_batch_1024", "env_step_ms")}
    results["bench_peer"] = {"peer": "SMAX", "jax": "0", "rounds": 3,
                             "rounds_detail": {**rounds, "smax_cpu_per_wall": [1.0] * 3},
                             **{k: 2.0 for k in rounds}, "ratio_batch_1": 1.0,
                             "ratio_batch_1024": 1.0, "ratio_env_step": 1.0}
    ran = bench_report.tables(results)["peer"]
    assert "SMAX did not run" not in ran and "| ours / SMAX |" in ran
    assert "| 2 (1-4) | 2 (1-4) | 1.00 |" in ran  # the median, the rounds' range, the ratio
    results["bench_peer"] = {"peer": "not run", "reason": ".venv-peer is not installed"}
    text = bench_report.tables(results)["peer"]
    assert "SMAX did not run (.venv-peer is not installed)" in text
    assert "(earlier run)" in text
    del results["bench_peer"]  # a results.json from before the peer existed
    assert "SMAX did not run." in bench_report.tables(results)["peer"]


def test_the_27_features_and_reference_scores_live_only_in_battle_md():
    for path in tracked(".md"):
        text = path.read_text()
        if path.name != "battle.md":
            assert "weak_target_in_range" not in text, path
            assert "| map1 | focus fire |" not in text, path


def test_generated_tables_move_with_the_csv(tmp_path):
    results = tmp_path / "results"
    shutil.copytree(ROOT / "data" / "results", results)
    csv = results / "table1_table.csv"
    csv.write_text(csv.read_text().replace("-269.04", "-111.04", 1))
    text = report.results_markdown(results, ROOT / "docs" / "results.template.md")
    assert "| map1 | RL | 0 | -111.0 |" in text
    assert text != (ROOT / "docs" / "results.md").read_text()


def test_write_results_md_writes_both_documents(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(ROOT / "docs", docs)
    battle = docs / "battle.md"
    battle.write_text(report.update_block(battle.read_text(), "reference_scores", "stale"))
    (docs / "results.md").write_text("stale")
    written = report.write_results_md(ROOT / "data" / "results", docs)
    assert written == [docs / "results.md", battle]
    assert battle.read_text() == (ROOT / "docs" / "battle.md").read_text()
    assert (docs / "results.md").read_text() == (ROOT / "docs" / "results.md").read_text()


def test_report_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="row 0 has 1 cells"):
        report.markdown_table(("a", "b"), [("x",)])
    with pytest.raises(ValueError, match=r"unknown placeholder.*nope"):
        report.fill_template("x\n{{ nope }}\n", {"table1": ""})
    with pytest.raises(ValueError, match="exactly one block"):
        report.update_block("no block here", "reference_scores", "")
    with pytest.raises(ValueError, match=r"results_dir: .*reference_scores.csv is missing"):
        report.reference_scores_markdown(tmp_path)
    with pytest.raises(ValueError, match=r"folder: .*results.json is missing"):
        bench_report.write_readme(tmp_path)
    header = "map,policy,mean,ci_low,ci_high,wins,timeouts,steps,return\n"
    for text, message in (("", r"reference_scores\.csv: not a readable table"),
                          ("map,policy\nmap1,random\n", r"not of the layout the notebooks "
                                                        r"write \(KeyError: 'mean'\)"),
                          (header + "map1,random,x,1,2,0.5,0,40,3\n",
                           r"not of the layout the notebooks write \(ValueError: Unknown "
                           r"format code")):
        (tmp_path / "reference_scores.csv").write_text(text)
        with pytest.raises(ValueError, match=message):
            report.reference_scores_markdown(tmp_path)


def test_the_pooled_captive_table_needs_one_protocol_in_both_provenances(tmp_path):
    import json
    import shutil

    names = ("conjectures_reactions_sessions", "table2_robustness_participants")
    for name in names:
        for ext in (".csv", ".provenance.json"):
            shutil.copy(ROOT / "data" / "results" / f"{name}{ext}", tmp_path / f"{name}{ext}")
    assert report._conjectures_pooled(tmp_path) == report.result_tables(
        ROOT / "data" / "results")["conjectures_pooled"]
    path = tmp_path / f"{names[1]}.provenance.json"
    prov = json.loads(path.read_text())
    prov["settings"]["experiment"]["combined_minutes"] = 45.0
    path.write_text(json.dumps(prov))
    with pytest.raises(ValueError, match=r"settings.experiment differ.*not one protocol"):
        report._conjectures_pooled(tmp_path)
    for name in names:
        prov = json.loads((ROOT / "data" / "results" / f"{name}.provenance.json").read_text())
        prov["settings"]["experiment"]["captive"] = False
        (tmp_path / f"{name}.provenance.json").write_text(json.dumps(prov))
    with pytest.raises(ValueError, match=r"captive is False; the pooled draws need captive"):
        report._conjectures_pooled(tmp_path)


def test_markdown_cells_escape_the_pipe():
    assert report.markdown_table(("x",), [("|T|",)]).splitlines()[-1] == r"| \|T\| |"


# --- no path of the machine, nothing outside the repository -----------------------------

def test_the_absolute_path_check_finds_paths():
    assert absolute_paths("OUT_DIR = '/work/main'\n") == ["/work/main"]
    assert absolute_paths('"[PosixPath(\'/tmp/pytest-1/figures/a.png\')]"') == ["/tmp/pytest-1"]
    assert absolute_paths("/home/u/x\n") == ["/home/u"]
    assert absolute_paths("OUT_DIR = '..'; figures/a.png; data/results/x.csv; a/tmp/b") == []


def test_no_committed_notebook_or_result_holds_an_absolute_path():
    """Fails until `make reproduce` has re-executed the notebooks with a relative OUT_DIR."""
    found = {}
    for path in tracked(".ipynb", ".csv", ".json", ".md"):
        hits = absolute_paths(path.read_text(errors="replace"))
        if hits:
            found[str(path.relative_to(ROOT))] = sorted(set(hits))
    assert not found, found


def test_nothing_refers_outside_the_repository():
    this = Path(__file__).resolve()
    found = [str(p.relative_to(ROOT)) for p in tracked(".py", ".md", ".ipynb", ".toml", ".txt",
                                                       ".json", ".cfg", "Makefile")
             if p.resolve() != this and OUTSIDE.search(p.read_text(errors="replace"))]
    assert not found, found


def test_reproduce_injects_out_dir_relative_to_the_notebook(tmp_path):
    assert out_dir_for(ROOT / "notebooks" / "01_battle_domain.ipynb") == ".."
    assert out_dir_for(tmp_path / "a" / "b" / "n.ipynb", tmp_path) == "../.."


def test_the_notebook_kernel_runs_without_the_callers_mpl_backend(monkeypatch):
    from critique.arithmetic import pinned
    from critique.reproduce import kernel_env

    monkeypatch.setenv("MPLBACKEND", "Agg")
    env = kernel_env()
    assert "MPLBACKEND" not in env and env["PATH"]
    assert kernel_env({"MPLBACKEND": "Agg", "X": "1"}) == pinned({"X": "1"})


def test_saved_paths_show_relative_to_the_out_dir(tmp_path):
    paths = SavedPaths([tmp_path / "figures" / "a.png", Path("../figures/a.svg")])
    assert paths[:1] == [tmp_path / "figures" / "a.png"]
    assert SavedPaths(paths[:1]).relative_to(tmp_path) == ["figures/a.png"]
    assert SavedPaths(paths[1:]).relative_to("..") == ["figures/a.svg"]
    with pytest.raises(ValueError, match=r"root: .* is not inside"):
        paths.relative_to(tmp_path / "elsewhere")


def test_make_reproduce_injects_a_relative_out_dir_and_renders_the_results(tmp_path, monkeypatch,
                                                                           capsys):
    """`critique.reproduce.main` on a copy of the layout, with the notebook execution stubbed."""
    import critique.reproduce as reproduce

    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / "01_x.ipynb").write_text("{}")
    shutil.copytree(ROOT / "data" / "results", tmp_path / "data" / "results")
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    (tmp_path / "docs" / "results.md").write_text("stale")
    calls = []
    monkeypatch.setattr(reproduce, "ROOT", tmp_path)
    monkeypatch.setattr(reproduce, "execute_notebook",
                        lambda path, out, parameters: calls.append(parameters) or 0.0)
    assert reproduce.main([]) == 0
    assert calls == [{"QUICK": False, "SEED": 0, "OUT_DIR": ".."}]
    committed = (ROOT / "docs" / "results.md").read_text()
    assert (tmp_path / "docs" / "results.md").read_text() == committed
    assert "rendered docs/results.md, docs/battle.md" in capsys.readouterr().out
    (tmp_path / "docs" / "results.md").write_text("stale")
    assert reproduce.main(["--quick"]) == 0
    assert calls[-1]["QUICK"] is True and calls[-1]["OUT_DIR"] == ".."
    assert (tmp_path / "docs" / "results.md").read_text() == "stale"


def test_make_reproduce_leaves_the_separate_notebooks_to_only(tmp_path, monkeypatch, capsys):
    """`make reproduce` skips the robustness notebook; `--only` runs just the ones named, and
    an unknown name is an error that lists the notebooks."""
    import critique.reproduce as reproduce

    (tmp_path / "notebooks").mkdir()
    for name in ("01_x", *reproduce.SEPARATE):
        (tmp_path / "notebooks" / f"{name}.ipynb").write_text("{}")
    ran = []
    monkeypatch.setattr(reproduce, "ROOT", tmp_path)
    monkeypatch.setattr(reproduce, "execute_notebook",
                        lambda path, out, parameters: ran.append(path.stem) or 0.0)
    assert reproduce.main(["--quick"]) == 0
    assert ran == ["01_x"]
    assert reproduce.main(["--quick", "--only", *reproduce.SEPARATE]) == 0
    assert ran[1:] == list(reproduce.SEPARATE)
    with pytest.raises(SystemExit):
        reproduce.main(["--only", "09_nothing"])
    assert "no notebook 09_nothing" in capsys.readouterr().err


def test_make_reproduce_passes_workers_and_scheduler_to_the_notebooks_that_have_them(
        tmp_path, monkeypatch, capsys):
    import nbformat

    import critique.reproduce as reproduce

    (tmp_path / "notebooks").mkdir()
    for name, source in (("01_a", "QUICK = False\nWORKERS = 2\nSCHEDULER = None"),
                         ("02_b", "QUICK = False")):
        cell = nbformat.v4.new_code_cell(source, metadata={"tags": ["parameters"]})
        nbformat.write(nbformat.v4.new_notebook(cells=[cell]),
                       tmp_path / "notebooks" / f"{name}.ipynb")
    calls = {}
    monkeypatch.setattr(reproduce, "ROOT", tmp_path)
    monkeypatch.setattr(reproduce, "execute_notebook",
                        lambda path, out, parameters: calls.update({path.stem: parameters}) or 0.0)
    assert reproduce.main(["--quick", "--workers", "3", "--scheduler", "tcp://h:8786"]) == 0
    assert calls["01_a"] == {"QUICK": True, "SEED": 0, "OUT_DIR": "..", "WORKERS": 3,
                             "SCHEDULER": "tcp://h:8786"}
    assert calls["02_b"] == {"QUICK": True, "SEED": 0, "OUT_DIR": ".."}
    assert ("02_b.ipynb has no parameter SCHEDULER, WORKERS; --scheduler/--workers does not "
            "apply to it") in capsys.readouterr().err
    assert reproduce.parameter_names(nbformat.read(tmp_path / "notebooks" / "01_a.ipynb",
                                                   as_version=4)) == {"QUICK", "WORKERS",
                                                                      "SCHEDULER"}
    with pytest.raises(SystemExit):
        reproduce.main(["--workers", "0"])
    assert "--workers must be >= 1; got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        reproduce.main(["--seed", "-1"])
    assert "--seed must be >= 0; got -1" in capsys.readouterr().err


def test_a_notebook_left_in_a_persons_mode_is_not_run(tmp_path):
    """Notebook 00 saved with ``SCRIPTED = False`` (a person's session) is refused before
    its kernel starts; the committed notebook itself is scripted."""
    import nbformat

    import critique.reproduce as reproduce

    committed = nbformat.read(ROOT / "notebooks" / "00_teach_it_yourself.ipynb", as_version=4)
    reproduce.check_committed(committed, Path("00.ipynb"))  # the committed one runs
    cell = nbformat.v4.new_code_cell("QUICK = False\nSCRIPTED = False  # you critique",
                                     metadata={"tags": ["parameters"]})
    path = tmp_path / "00_x.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), path)
    with pytest.raises(ValueError, match=r"00_x\.ipynb: its parameters cell sets SCRIPTED = "
                                         r"False; set it back to True"):
        reproduce.execute_notebook(path, tmp_path / "out.ipynb", {"QUICK": True})
    assert not (tmp_path / "out.ipynb").exists()


def test_reproduce_check_compares_each_table_written_with_the_committed_one(tmp_path, monkeypatch,
                                                                            capsys):
    """`--check` runs the notebook in a scratch copy (execution stubbed: it rewrites one
    table as committed, changes another, writes a new one, leaves the rest) and reports
    each table it wrote; the layout itself is untouched."""
    import critique.reproduce as reproduce

    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / "01_x.ipynb").write_text("{}")
    results = tmp_path / "data" / "results"
    results.mkdir(parents=True)
    for name, text in (("same.csv", "a,b\n1,2\n"), ("moved.csv", "a,b\n1,2\n3,4\n"),
                       ("untouched.csv", "a\n1\n")):
        (results / name).write_text(text)
    (results / ".cache").mkdir()  # the task cache a make reproduce leaves: not copied
    (results / ".cache" / "task.pkl").write_text("x")
    seen = {}

    def run(path, out, parameters):
        scratch = (path.parent / parameters["OUT_DIR"]).resolve() / "data" / "results"
        seen.update(parameters=parameters, scratch=scratch,
                    read=(scratch / "untouched.csv").read_text(),
                    cache=(scratch / ".cache").exists())
        (scratch / "same.csv").write_text("a,b\n1,2\n")
        (scratch / "moved.csv").write_text("a,b\n1,2\n3,5\n")
        (scratch / "new.csv").write_text("a\n")
        return 0.0

    monkeypatch.setattr(reproduce, "ROOT", tmp_path)
    monkeypatch.setattr(reproduce, "execute_notebook", run)
    assert reproduce.main(["--check"]) == 1
    out = capsys.readouterr().out
    assert seen["parameters"] == {"QUICK": False, "SEED": 0, "OUT_DIR": ".."}
    assert seen["read"] == "a\n1\n" and not seen["cache"] and not seen["scratch"].exists()
    assert "same.csv: identical" in out and "new.csv: not committed" in out
    assert "moved.csv: differs at line 3: '3,5', committed '3,4' (3 lines, committed 3)" in out
    assert "untouched.csv" not in out and "1 table(s) differ" in out
    assert sorted(p.name for p in results.iterdir()) == [".cache", "moved.csv", "same.csv",
                                                         "untouched.csv"]
    assert (results / "moved.csv").read_text() == "a,b\n1,2\n3,4\n"
    assert not (tmp_path / "docs").exists()  # nothing rendered
