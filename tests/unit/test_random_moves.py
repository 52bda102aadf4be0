"""Random moves: the same seed gives the same moves everywhere (pinned here to the bit), inside the margins, with
the largest joint change at least min_move_deg; [random] combines with [sweep]; summary.json's statistics."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace

import numpy as np
import pytest

from orchestrator import scenario
from orchestrator.random_moves import RandomMoves, draw, moves
from orchestrator.scenario import ScenarioError
from orchestrator.study import summary, tables, write

ARM = scenario.ARM
# random-200's move 0: Python's Mersenne Twister from a string seed and float arithmetic, the same on any machine
FIRST_Q0 = (-2.014260566388498, -0.47841445420327444, 0.041397053466903366)
FIRST_QF = (0.17780907358547315, -1.8703341239251123, 3.0613694024934985)


def test_the_seeded_moves_are_fixed() -> None:
    spec = scenario.load("random-200").random
    first = draw(spec, 0, ARM.q_min, ARM.q_max)
    assert (first.q0, first.q_target, first.payload_mass) == (FIRST_Q0, FIRST_QF, 0.0)
    assert draw(spec, 137, ARM.q_min, ARM.q_max) == next(moves(spec, ARM.q_min, ARM.q_max, start=137))


def test_moves_keep_the_margins_and_the_minimum_move() -> None:
    spec = RandomMoves(moves=300, seed=7, payload_mass=(0.0, 1.0, 2.25), min_move=math.radians(30.0),
                       margin=math.radians(10.0))
    drawn = list(moves(spec, ARM.q_min, ARM.q_max))
    assert [m.index for m in drawn] == list(range(300))
    for m in drawn:
        for q in (m.q0, m.q_target):
            assert all(lo + spec.margin <= v <= hi - spec.margin
                       for v, lo, hi in zip(q, ARM.q_min, ARM.q_max, strict=True))
        assert max(abs(a - b) for a, b in zip(m.q0, m.q_target, strict=True)) >= spec.min_move
    assert {m.payload_mass for m in drawn} == {0.0, 1.0, 2.25}
    other = RandomMoves(300, 8, spec.payload_mass, spec.min_move, spec.margin)
    assert drawn != list(moves(other, ARM.q_min, ARM.q_max))  # another seed, other moves


def test_random_combines_with_sweep_point_by_point(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('name = "rs"\ndescription = "x"\n[random]\nmoves = 3\nseed = 2\npayload_mass = [2.25]\n'
                    '[sweep]\n"controller.lam" = [10.0, 100.0]\n')
    s = scenario.load(path)
    points = s.points()
    assert s.n_points() == len(points) == 6 and s.is_study
    assert [a for a, _ in points] == [{"controller.lam": lam, "random.move": k} for k in range(3)
                                      for lam in (10.0, 100.0)]  # the moves outside: a grown study keeps its numbers
    assert points[2][1].move == points[3][1].move and points[1][1].move != points[2][1].move
    assert all(p.plant.payload_mass == p.controller.model_payload_mass == 2.25 for _, p in points)
    assert points[3][1].controller.lam == 100.0 and points[3][1].random is None
    grown = scenario.load(path, ["random.moves=4"]).points()
    assert [(a, p.identity()) for a, p in grown[:6]] == [(a, p.identity()) for a, p in points]
    assert [a["random.move"] for a, _ in grown[6:]] == [3, 3]


@pytest.mark.parametrize(("table", "words"), [
    ("moves = 0\nseed = 1", "random.moves must be >= 1"),
    ("seed = 1", "missing key random.moves"),
    ("moves = 3\nseed = 1\npayload_mass = [30.0]", "random.payload_mass = 30 kg is outside"),
    ("moves = 3\nseed = 1\ncolour = 2", "unknown key random.colour"),
    ("moves = 3\nseed = 1\nmin_move_deg = 400.0", "no move of at least 400 deg"),
    ("moves = 3\nseed = 1\nmargin_deg = 170.0", "leaves no room"),
])
def test_a_bad_random_table_is_refused_naming_the_key(tmp_path, table, words) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f'name = "r"\ndescription = "x"\n[random]\n{table}\n')
    with pytest.raises(ScenarioError, match=words):
        scenario.load(path)


def test_the_summary_counts_and_ranks_what_the_points_measured() -> None:
    points = [{"error": None, "metrics": {"time_to_rest": t, "cost_to_rest": 10 * t, "overshoot_pct": [1, 2, 3],
                                          "peak_torque_ratio": [0.5, 1.0, 0.2]}} for t in (0.1, 0.2, 0.3, 0.4)]
    points += [{"error": "refused", "metrics": None}, {"error": None, "metrics": {"time_to_rest": None}}]
    got = summary.summarize(points)
    assert (got["points"], got["failed"], got["reached_rest"]) == (6, 1, 4)
    t = got["metrics"]["time_to_rest"]
    assert t["count"] == 4 and t["median"] == pytest.approx(0.25) and t["p90"] == pytest.approx(0.37)
    assert t["worst"] == 0.4 and got["metrics"]["overshoot_max_pct"]["worst"] == 3
    assert got["metrics"]["fuel_to_rest"] == {"count": 0, "median": None, "p90": None, "worst": None}


def test_the_pareto_front_keeps_exactly_the_undominated_points() -> None:
    from orchestrator.plots import pareto_front

    points = [(0.26, 82.0), (0.27, 115.0), (0.32, 55.0), (0.46, 69.5), (0.32, 55.0), (0.20, 200.0)]
    assert pareto_front(points) == [True, False, True, False, True, True]  # equal points dominate neither


def test_what_a_random_table_leaves_out_takes_the_documented_defaults(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('name = "r"\ndescription = "x"\n[random]\nmoves = 4\nseed = 3\n')
    spec = scenario.load(path).random
    assert (spec.payload_mass, spec.min_move, spec.margin) == ((0.0,), math.radians(10.0), math.radians(5.0))
    assert scenario.load(path).points()[2][1].plant.payload_mass == 0.0


def _three_summaries(fuel: float | None) -> list[dict]:
    """Three points' summaries as run_sweep gives them; the second refused (no metrics)."""
    move = {"q0_deg": [10.0, -20.0, 30.0], "q_target_deg": [15.0, -20.0, 60.0], "size_deg": 30.0,
            "payload_carried_kg": 2.25, "payload_believed_kg": 2.25}
    return [{"label": f"random.move={k}", "move": move, "error": "refused" if k == 1 else None, "T_sync": 0.3,
             "metrics": None if k == 1 else {"overshoot_pct": [1, 2, 3], "settling_time_2pct": 0.2,
                                              "settling_time_half_deg": 0.25, "time_to_rest": 0.3 + k,
                                              "fuel_to_rest": fuel, "cost_to_rest": 80.0,
                                              "peak_torque_ratio": [1.0, 0.5, 0.2]}} for k in range(3)]


def test_a_large_studys_table_is_the_same_csv_without_the_markdown(tmp_path) -> None:
    s = scenario.load("random-200", ["random.moves=3"])
    points = _three_summaries(fuel=50.0)
    small = tables.write_table(tmp_path / "small", s, points)
    large = tables.write_table(tmp_path / "large", s, iter(points), markdown=False)  # streamed: read once
    parquet = ["random-200_table.parquet"] if importlib.util.find_spec("pyarrow") else []
    assert [p.name for p in small] == ["random-200_table.csv", "random-200_table.md", *parquet]
    assert [p.name for p in large] == ["random-200_table.csv", *parquet]
    assert large[0].read_bytes() == small[0].read_bytes()
    assert large[0].read_text().count("\n") == 4 and "refused" in large[0].read_text()


def test_a_studys_parquet_table_holds_the_csvs_rows_typed(tmp_path) -> None:
    pq = pytest.importorskip("pyarrow.parquet", reason="Parquet tables need the 'parquet' extra (CI installs it)")
    import csv

    s = scenario.load("random-200", ["random.moves=3"])
    points = _three_summaries(fuel=None)
    csv_path, parquet_path = tables.write_table(tmp_path, s, points, markdown=False)
    table = pq.read_table(parquet_path).to_pylist()
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert [r["point"] for r in table] == [r["point"] for r in rows] == [f"random.move={k}" for k in range(3)]
    assert [r["error"] for r in table] == ["", "refused", ""]
    assert table[2]["time to rest (s)"] == 2.3 and table[1]["time to rest (s)"] is None
    assert table[0]["fuel to rest (N m s)"] is None  # a metric the point did not have
    optimum = {name for name, _ in tables.OPTIMUM_COLUMNS}  # empty: this study did not solve the optimum
    assert all(isinstance(table[0][name], float) for name in tables.TABLE_HEADER[2:-1]
               if "fuel" not in name and name not in optimum)
    assert all(table[0][name] is None for name in optimum) and [r["#"] for r in table] == [0, 1, 2]
    assert table[0]["q_target j3 (deg)"] == 60.0 and table[0]["payload carried (kg)"] == 2.25


def test_progress_counts_failures_and_starts_afresh_for_the_next_study() -> None:
    import io

    from orchestrator.study.progress import StudyProgress

    out = io.StringIO()  # not a terminal: plain lines, at the start and the end of each study
    p = StudyProgress(out)
    for done, label in ((0, "start"), (1, "a"), (2, "b (error)"), (3, "c")):
        p(done, 3, label)
    for done, label in ((0, "start"), (1, "x")):
        p(done, 1, label)
    lines = out.getvalue().splitlines()
    assert [line.split(" points")[0] for line in lines] == ["0/3", "3/3", "0/1", "1/1"]
    assert p.failed == 1 and "1 failed" in lines[1]


def test_progress_keeps_moving_while_no_point_finishes(monkeypatch) -> None:
    """Issue 29: with --optimum the bar sat at 0/20 for 80 s. The heartbeat says what is being worked on."""
    import io
    import time

    from orchestrator.study import progress

    monkeypatch.setattr(progress, "PLAIN_EVERY", 0.05)
    monkeypatch.setattr(progress, "HEARTBEAT", 0.01)
    out = io.StringIO()
    p = progress.StudyProgress(out, working="solving the moves' optima")
    p(0, 20, "start")
    time.sleep(0.3)  # no point finishes meanwhile
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) >= 3 and all(line.startswith("0/20 points") for line in lines)
    assert "(working: solving the moves' optima)" in lines[-1]
    quiet = len(lines)
    time.sleep(0.1)
    assert len(out.getvalue().splitlines()) == quiet  # closed: nothing more


def test_a_study_that_sweeps_the_law_is_summarised_per_law_not_pooled(law_study) -> None:
    """Issue 29: a pooled median of NMTF and NMTF+ (about 2.7 and 1.0) described neither."""
    s, points = law_study(4)
    got = summary.grouped(s, points)
    assert (got["points"], got["grouped_by"]) == (8, ["controller.law"]) and "metrics" not in got
    assert [g["label"] for g in got["groups"]] == ["controller.law=nmtf", "controller.law=nmtf+"]
    for g in got["groups"]:
        mine = [p for p in points if p["assignment"]["controller.law"] == g["group"]["controller.law"]]
        assert g["points"] == 4
        assert g["metrics"]["cost_to_rest"]["median"] == pytest.approx(
            float(np.median([p["metrics"]["cost_to_rest"] for p in mine])))
        assert g["against_the_optimum"]["J_ratio"]["worst"] == max(p["optimum"]["J_ratio"] for p in mine)
    lines = summary.comparison_lines(got)
    assert "J/J_opt median" in lines[0] and lines[1].startswith("controller.law=nmtf ") and "4 / 4" in lines[1]
    assert summary.grouped(replace(s, sweep={}), points)["metrics"]["time_to_rest"]["count"] == 8  # no sweep: pooled


def test_a_study_draws_per_group_cdfs_and_the_ratio_against_the_move_size(law_study, tmp_path) -> None:
    s, points = law_study(4)
    files = write.write_study(tmp_path, s, points)
    names = {p.name for p in files}
    assert {"laws_cdf.png", "laws_scatter.png", "laws_distribution.png", "summary.json"} <= names
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names if n.endswith(".png"))


@pytest.mark.parametrize("failed", [None, math.nan], ids=["read back from its file", "as solved"])
def test_a_point_whose_optimum_failed_is_judged_against_its_moves_best(law_study, failed) -> None:
    """A failed solve's J_opt is NaN, written as null: on a resume (or a study too large to hold, read back from
    its files) with_best_optimum compared the best J_opt with None and raised TypeError; as solved, NaN kept the
    failed optimum though another point of the move had found one."""
    s, points = law_study(4)
    points[0]["optimum"] = {"success": False, "J_opt": failed, "T_opt": failed, "J_ratio": failed, "T_ratio": failed}
    points[1]["optimum"] = {"success": True, "J_opt": 60.0, "T_opt": 0.25, "J_ratio": 1.0, "T_ratio": 1.0}
    best = summary.best_optima(s, points)
    got = summary.with_best_optimum(s, points[0], best)
    assert got["optimum"]["J_opt"] == 60.0 and got["optimum"]["T_opt"] == 0.25 and got["optimum"]["from_another_point"]
    assert got["optimum"]["J_ratio"] == pytest.approx(points[0]["metrics"]["cost_to_rest"] / 60.0)
    assert summary.with_best_optimum(s, points[1], best) is points[1]


def test_a_studys_figures_keep_a_zero_as_zero(law_study, tmp_path, monkeypatch) -> None:
    """A time, fuel or move size of exactly 0 is a value, not a missing one: ``finite(v) or nan`` made it NaN (0.0
    is falsy), so the figures left it out; a point with no such figure is still NaN."""
    from orchestrator.study import figures

    s, points = law_study(2)
    points[0]["metrics"].update(time_to_rest=0.0, cost_to_rest=0.0, fuel_to_rest=0.0)
    points[0]["move"] = {**points[0]["move"], "size_deg": 0.0}
    points[0]["optimum"] = {**points[0]["optimum"], "J_ratio": 0.0}
    points[1]["metrics"]["time_to_rest"] = None
    drawn: dict[str, tuple] = {}

    def keep(name):
        def draw(path, *args):
            drawn[name] = args
            return path
        return draw

    for name in ("study_figure", "cdf_figure", "scatter_figure"):
        monkeypatch.setattr(figures, name, keep(name))
    figures.write_figures(tmp_path, s, points)
    t, j, fuel, _ = drawn["study_figure"]
    assert t[0] == j[0] == fuel[0] == 0.0 and np.isnan(t[1]) and np.isfinite(t[2:]).all()
    group = drawn["cdf_figure"][0][summary.group_label(s, points[0])]
    assert group["time"][0] == group["J"][0] == group["size"][0] == group["ratio"][0] == 0.0


def test_a_lambda_sweep_under_two_laws_draws_one_trade_off_curve_per_law(tmp_path) -> None:
    from orchestrator.plots import tradeoff_figure

    groups = {"controller.law=nmtf": [(10.0, 0.43, 76.0), (100.0, 0.30, 53.0), (1000.0, 0.26, 83.0)],
              "controller.law=nmtf+": [(10.0, 0.31, 39.0), (100.0, 0.22, 42.0), (1000.0, 0.16, 64.0)]}
    path = tradeoff_figure(tmp_path / "t.png", groups, "lam-law", [(100.0, 0.21, 43.0)])
    assert path.stat().st_size > 10_000


def test_every_point_of_a_move_is_judged_against_the_best_optimum_its_study_found(law_study) -> None:
    """The optimum solver is local: warm-started from NMTF's run it settled, on 18 of laws-random-200's moves, in an
    optimum NMTF+ beat by up to a third. Each point is judged against the best optimum of its move in the study."""
    s, points = law_study(4)
    points[0]["optimum"] = {"success": True, "J_opt": 100.0, "T_opt": 0.30, "J_ratio": 2.0, "T_ratio": 1.0}
    points[1]["optimum"] = {"success": True, "J_opt": 60.0, "T_opt": 0.25, "J_ratio": 1.0, "T_ratio": 1.0}
    best = summary.best_optima(s, points)
    nmtf, plus = (summary.with_best_optimum(s, p, best) for p in points[:2])
    assert nmtf["optimum"]["J_opt"] == plus["optimum"]["J_opt"] == 60.0 and nmtf["optimum"]["T_opt"] == 0.25
    assert nmtf["optimum"]["J_ratio"] == pytest.approx(points[0]["metrics"]["cost_to_rest"] / 60.0)
    assert nmtf["optimum"]["from_another_point"] and plus is points[1]  # the best one's own point is unchanged
    other = summary.with_best_optimum(s, points[2], best)  # another move: its own optimum
    assert other is points[2]
