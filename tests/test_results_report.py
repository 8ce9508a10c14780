"""The headline results: the committed tables match results.json; figures keep their colour and line rules."""

from __future__ import annotations

from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def report(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))
    import plot_results
    import results_table

    return plot_results, results_table


@pytest.fixture
def drawn(report, monkeypatch):
    """Every figure the report saves: file name -> one list per axes of (label, colour, line style).

    Closes every open figure after the test, whether it passed or not.
    """
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    plot_results, _ = report
    figures: dict[str, list[list[tuple[str, str, str]]]] = {}
    original = plot_results.save_figure

    def keep(fig, out, dpi):
        figures[Path(out).name] = [
            [(line.get_label(), line.get_color(), line.get_linestyle()) for line in ax.get_lines()] for ax in fig.axes
        ]
        return original(fig, out, dpi)

    monkeypatch.setattr(plot_results, "save_figure", keep)
    yield figures
    plt.close("all")


def test_committed_tables_match_the_results(report):
    plot_results, results_table = report
    rows = plot_results.read_rows([results_table.RESULTS])
    for path, (block, (start, end)) in results_table.blocks(rows).items():
        text = path.read_text(encoding="utf-8")
        inside = text.split(start, 1)[1].split(end, 1)[0].strip()
        assert inside == block, f"{path} is stale: run python recipes/results_table.py --write"


def test_table_counts_first_success_and_holding(report):
    _, results_table = report

    def row(seed, frames, success, variant="ppo-nrt-reward"):
        return {
            "task": "SparseAnt",
            "variant": variant,
            "seed": seed,
            "frames": frames,
            "eval_success_rate": success,
            "eval_return": 0.0,
        }

    rows = [row(0, 100, 0.2), row(0, 200, 0.9), row(0, 300, 0.8), row(1, 100, 0.9), row(1, 200, 0.5), row(1, 300, 1.0)]
    rows += [row(0, 100, 1.0, "ppo-nrt-reward/study")]  # a tagged study row: not a headline variant
    lines = results_table.table(rows).splitlines()
    assert lines[2:] == ["| SparseAnt | ppo-nrt-reward | 0, 1 | 300 | 200 / 100 | 1 of 2 | 0.90 |"]
    with pytest.raises(
        SystemExit, match=r"README.md: no <!-- results-table:start --> \.\.\. <!-- results-table:end --> block"
    ):
        results_table.replace_block("no markers here", "x", Path("README.md"))
    twice = f"{results_table.START}\nold\n{results_table.END}'))\n{results_table.END}\n"
    repeated = r"README.md: <!-- results-table:end --> appears more than once, on lines 3, 4"
    with pytest.raises(SystemExit, match=repeated):
        results_table.replace_block(twice, "x", Path("README.md"))


def test_write_blocks_rewrites_each_file_between_its_markers_or_none(report, tmp_path):
    _, results_table = report
    rows = [{"task": "SparseHopper", "variant": "sac", "seed": 0, "frames": 25, "eval_success_rate": 0.9}]
    files = {path.relative_to(results_table.ROOT): markers for path, (_, markers) in results_table.blocks([]).items()}
    for relative, (start, end) in files.items():
        (tmp_path / relative).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / relative).write_text(f"head\n{start}\nold\n{end}\ntail\n", encoding="utf-8")
    written = results_table.write_blocks(rows, tmp_path)
    assert sorted(written) == sorted(tmp_path / relative for relative in files)
    for path, (block, (start, end)) in results_table.blocks(rows, tmp_path).items():
        assert path.read_text(encoding="utf-8") == f"head\n{start}\n{block}\n{end}\ntail\n"
    study = tmp_path / "docs" / "shaping_study.md"
    study.write_text("no markers", encoding="utf-8")
    before = {path: path.read_text(encoding="utf-8") for path in written}
    with pytest.raises(SystemExit, match="shaping_study.md: no <!-- sac-study:start -->"):
        results_table.write_blocks(rows + [{**rows[0], "seed": 1}], tmp_path)
    assert {path: path.read_text(encoding="utf-8") for path in written} == before  # nothing half-written


def test_study_table_lists_every_tagged_setting_and_reads_each_seed(report):
    _, results_table = report

    def row(variant, seed, frames, success, task="SparseHopper"):
        return {"task": task, "variant": variant, "seed": seed, "frames": frames, "eval_success_rate": success}

    rows = [row("sac-nrt-reward/x", 1, 50, 0.0), row("sac-nrt-reward/x", 1, 25, 0.9)]  # out of frame order
    rows += [row("sac-nrt-reward/x", 0, frames, x) for frames, x in [(25, 0.8), (50, 0.5), (75, 1.0)]]
    rows += [row("sac-nrt-reward", 0, 25, 1.0), row("ppo-nrt-reward", 0, 25, 1.0), row("sac", 0, 25, 0.0, "SparseAnt")]
    lines = results_table.study_table(rows, budget=50).splitlines()
    assert lines[0].endswith("| ≥ 0.8 from there | best | final | held, of those run to 50 |")
    assert lines[2:] == [  # seeds stopped before 50 frames are not read for holding
        "| SparseHopper | sac-nrt-reward | 0 | 25 | 25 | 1 of 1 | 1.0 | 1.0 | 0 of 0 |",
        "| SparseHopper | sac-nrt-reward/x | 0, 1 | 75 / 50 | 25 / 25 | 2 of 3 / 1 of 2 | 1.0 / 0.9 | 1.0 / 0.0 "
        "| 0 of 2 |",
        "| SparseAnt | sac | 0 | 25 | never | - | 0.0 | 0.0 | 0 of 0 |",
    ]
    missing = r"shaping_study.md: no <!-- sac-study:start --> \.\.\. <!-- sac-study:end -->"
    with pytest.raises(SystemExit, match=missing):
        results_table.replace_block(
            "<!-- results-table:start --><!-- results-table:end -->",
            "x",
            Path("docs/shaping_study.md"),
            (results_table.STUDY_START, results_table.STUDY_END),
        )


def test_headline_figures_have_few_lines_and_fixed_colours(report, drawn, tmp_path):
    plot_results, results_table = report
    rows = plot_results.read_rows([results_table.RESULTS])
    paths = plot_results.plot_headlines(rows, tmp_path)
    assert {p.name for p in paths} >= {
        "headline_SparseAnt.png", "headline_SparseHalfCheetah.png", "headline_NChain-9.png"
    }
    for panels in drawn.values():
        for lines in panels:
            assert 1 <= len(lines) <= 6
            for label, colour, _ in lines:
                assert "/" not in label  # shipped defaults only
                assert colour == plot_results.COLOURS[label.split(" (")[0]]


def test_curves_give_every_variant_of_a_panel_its_own_line(report, drawn, tmp_path):
    plot_results, results_table = report
    plot_results.plot_runs([results_table.RESULTS], tmp_path / "curves.png")
    styles = [[(colour, style) for _, colour, style in lines] for lines in drawn["curves.png"]]
    assert max(len(panel) for panel in styles) > 10  # more variants in a panel than one colour cycle
    for panel in styles:
        assert len(set(panel)) == len(panel)


def test_every_study_factor_draws_from_rows_that_exist(report, tmp_path):
    plot_results, results_table = report
    import plot_study

    rows = plot_results.read_rows([results_table.RESULTS])
    for name, (_, settings) in plot_study.FACTORS.items():
        missing = [
            (task, variant) for task, variant, _ in settings if not plot_results.seed_curves(rows, task, variant)
        ]
        assert missing == [], f"factor {name}: no rows for {missing}"
        assert plot_study.plot_factor(rows, name, tmp_path / f"{name}.png").stat().st_size > 0
    with pytest.raises(SystemExit, match=r"factor 'fraction': no rows for any of \[\('SparseHalfCheetah'"):
        plot_study.plot_factor([], "fraction", tmp_path / "none.png")


def test_the_variant_lists_have_one_home(report):
    import variants

    plot_results, _ = report
    assert plot_results.HEADLINE_VARIANTS is variants.FAMILIES  # the figures draw the lists the recipes accept
