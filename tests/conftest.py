"""Both FMUs built once per test session, fresh from this checkout (never from the user's build cache), the
synthetic summaries of a two-law study over random moves that the study, figure and report tests read, and the
test tiers (:data:`TIERS`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest

from orchestrator.runner import build_fmus_into

# Test tiers (issue 30). `pytest -q` runs every test; `pytest -m "not slow and not interop and not dask"` runs the
# math and the FMU basics (about 45 s on 2 cores). A test is slow if it takes over about a second with its setup
# (as measured in the fast tier, where no earlier test has warmed the PI designs it needs: some of these take
# 0.5-1 s alone), or if it forks processes, starts a cluster or a browser, compiles, or builds FMUs of its own; the
# session's `fmus` counts once. The one table of who is where: a folder (ends in /), a file, or a test function (all
# of its parameters) -> (marker, why). The most specific entry wins; the markers are registered in pyproject.toml,
# and tests/unit/test_tiers.py fails on an entry that names nothing.
TIERS: dict[str, tuple[str, str]] = {
    # ---- other hosts and Dask --------------------------------------------------------------------------------
    "tests/interop/": ("interop", "our FMUs in a C host, other Pythons and libcosim: builds venvs, forks hosts"),
    "tests/integration/test_dask_engine.py": ("dask", "starts local Dask clusters"),
    # ---- fmu -------------------------------------------------------------------------------------------------
    "tests/fmu/test_boundary.py": ("slow", "all of it reads one host run in a Python of its own, 4 s"),
    "tests/fmu/test_many_instances.py": ("slow", "120 instances in Pythons of their own; a 15 s soak"),
    "tests/fmu/test_compliance.py::test_bad_input_table_covers_both_fmus_and_the_host_survives":
        ("slow", "runs the bad-input host in a Python of its own, 1.5-2 s"),
    "tests/fmu/test_compliance.py::test_bad_input_is_refused_named_and_survivable":
        ("slow", "reads that host's run"),
    "tests/fmu/test_compliance.py::test_cross_check_files_follow_the_rules":  # these four share the fixture that
        ("slow", "runs nmtf build-fmus --cross-check: builds its own FMUs"),  # builds the cross-check files
    "tests/fmu/test_compliance.py::test_fmpy_s_vendor_repository_validator_validates_both_fmus":
        ("slow", "builds its own FMUs; fmpy's validator in a Python of its own"),
    "tests/fmu/test_compliance.py::test_replaying_the_input_file_reproduces_the_reference":
        ("slow", "builds its own FMUs"),
    "tests/fmu/test_compliance.py::test_the_references_are_the_models_own_numbers": ("slow", "builds its own FMUs"),
    "tests/fmu/test_controller_fmu.py::test_no_stable_default_design_refuses_every_step":
        ("slow", "searches every PI design, 6 s"),
    "tests/fmu/test_controller_fmu.py::test_a_second_run_in_one_process_after_the_first_folder_was_deleted":
        ("slow", "runs in a Python of its own"),
    "tests/fmu/test_controller_fmu.py::test_a_second_run_when_puma_plant_was_first_imported_from_a_deleted_folder":
        ("slow", "runs in a Python of its own"),
    "tests/fmu/test_controller_plus_fmu.py::test_fmu_state_in_the_middle_of_a_move_replays_bit_for_bit":
        ("slow", "NMTF+ moves, 1 s"),
    "tests/fmu/test_controller_plus_fmu.py::test_law_1_without_casadi_refuses_naming_the_package":
        ("slow", "runs in a Python of its own"),
    "tests/fmu/test_controller_plus_fmu.py::test_the_fmu_ships_the_compiled_problem_and_a_fresh_host_needs_no_compiler":
        ("slow", "runs in a Python of its own"),
    "tests/fmu/test_controller_plus_fmu.py::"
    "test_every_nmtf_plus_scenario_key_reaches_the_fmu_and_the_in_process_law_alike": ("slow", "3 NMTF+ moves, 1 s"),
    "tests/fmu/test_controller_plus_fmu.py::test_the_fmu_logs_which_compiled_problem_it_solves_or_why_none":
        ("slow", "each runs in a Python of its own, which may solve NMTF+ uncompiled: up to 7 s"),
    "tests/fmu/test_plant_fmu.py::test_cli_builds_a_valid_plant_fmu": ("slow", "builds its own plant FMU"),
    "tests/fmu/test_plant_fmu.py::test_build_leaves_no_staging_modules_behind": ("slow", "builds its own FMUs"),
    "tests/fmu/test_start_values.py::test_every_declared_bound_is_accepted_and_just_outside_it_refused":
        ("slow", "every parameter at and past its bounds, 0.6-1 s each"),
    # ---- integration -----------------------------------------------------------------------------------------
    "tests/integration/test_readme_example.py": ("slow", "runs the README's script in a Python of its own, 2.5 s"),
    "tests/integration/test_real_arm.py": ("slow", "both laws on the real arm, 0.5-1 s a run"),
    "tests/integration/test_encoders.py::test_the_papers_cases_with_encoders_told_come_to_rest_without_chatter":
        ("slow", "two 2 s runs each, told and untold, 0.8 s"),
    "tests/integration/test_report.py": ("slow", "a study's report: its figures (1 s), then chromium (2 s)"),
    "tests/integration/test_study_optimum.py": ("slow", "forks workers, solves each move's optimum"),
    "tests/integration/test_cli.py::test_run_writes_series_metrics_and_figures": ("slow", "nmtf run, 1 s"),
    "tests/integration/test_cli.py::test_run_under_nmtf_plus_reports_its_plan_and_reaches_rest_near_the_optimum":
        ("slow", "nmtf run, 1 s"),
    "tests/integration/test_cli.py::test_sweep_runs_in_parallel_and_resumes": ("slow", "forks workers, 2 s"),
    "tests/integration/test_cli.py::test_paper_table_iv_puts_the_papers_numbers_beside_ours": ("slow", "1.3 s"),
    "tests/integration/test_cli.py::test_paper_table_vi_comes_to_rest_in_every_row": ("slow", "6 runs, 1-2 s"),
    "tests/integration/test_cli.py::test_a_sweep_point_run_with_other_settings_is_run_again": ("slow", "forks workers"),
    "tests/integration/test_cli.py::test_a_sweep_point_failing_the_pi_check_is_refused_unless_forced":
        ("slow", "forks workers"),
    "tests/integration/test_cli.py::test_a_failed_rerun_leaves_the_earlier_results_as_they_were":
        ("slow", "nmtf run twice, 1 s"),
    "tests/integration/test_cli.py::test_a_build_onto_a_full_disk_leaves_the_earlier_fmu_and_a_damaged_fmu_is_named":
        ("slow", "builds its own FMUs, 2.6 s"),
    "tests/integration/test_cosim.py::test_stop_once_at_rest": ("slow", "1 s"),
    "tests/integration/test_design_cli.py::test_run_sets_the_designed_gains_and_box_on_the_controller":
        ("slow", "nmtf run, 1 s"),
    "tests/integration/test_design_cli.py::test_run_refuses_a_failing_check_and_force_runs_it_loudly":
        ("slow", "nmtf run twice, 1 s"),
    "tests/integration/test_design_cli.py::test_sweep_shows_the_refused_point": ("slow", "forks a worker"),
    "tests/integration/test_disturbances.py::test_the_co_simulation_equals_the_inprocess_loop_under_every_departure":
        ("slow", "20 closed loops, 2-3 s"),
    "tests/integration/test_disturbances.py::test_nmtf_plus_comes_to_rest_and_costs_no_more_than_the_paper_s_law":
        ("slow", "22 closed loops, 5 s"),
    "tests/integration/test_disturbances.py::"
    "test_the_start_value_host_costs_nmtf_plus_little_beside_a_host_that_propagates": ("slow", "4 closed loops, 1 s"),
    "tests/integration/test_disturbances.py::test_nmtf_run_judges_a_disturbed_run_against_the_hindsight_bound":
        ("slow", "solves the hindsight bound, 8 s"),
    "tests/integration/test_disturbances.py::"
    "test_nmtf_plus_believing_a_heavy_payload_it_does_not_carry_comes_to_rest_near_the_optimum": ("slow", "1 s"),
    "tests/integration/test_hand_off_box_corners.py::test_a_box_too_large_for_the_gains_fails_the_corner_runs":
        ("slow", "1 s"),
    "tests/integration/test_hand_off_box_corners.py::test_from_every_corner_the_pi_stays_within_u_max_and_comes_to_rest":
        ("slow", "209 checked designs: 0.5 s while the design cache is warm, 100 s after a change to the code"
                 " it is keyed by"),
    "tests/integration/test_interrupt.py::test_nmtf_run_stops_on_ctrl_c_within_a_second_with_status_130":
        ("slow", "signals nmtf run in a Python of its own, 4 s"),
    "tests/integration/test_interrupt.py::test_sigterm_to_a_sweep_stops_its_workers_and_exits_within_5_s":
        ("slow", "forks workers, 6 s"),
    "tests/integration/test_interrupt.py::test_ctrl_c_to_a_sweep_stops_it_and_its_workers_within_5_s":
        ("slow", "forks workers, 6 s"),
    "tests/integration/test_interrupt.py::test_the_workers_of_a_killed_sweep_die_with_it":
        ("slow", "forks workers, 2.5 s"),
    "tests/integration/test_interrupt.py::test_cancelling_a_study_stops_its_pool_workers_and_no_other_child_process":
        ("slow", "forks workers"),
    "tests/integration/test_readme_tables.py::test_the_readme_shows_what_nmtf_run_case_ii_prints":
        ("slow", "nmtf run, 1 s"),
    "tests/integration/test_reuse_in_one_process.py::test_the_unpacked_copies_are_removed_when_the_process_exits":
        ("slow", "runs in a Python of its own"),
    "tests/integration/test_reuse_in_one_process.py::test_a_pool_worker_removes_the_copies_it_made_when_it_exits":
        ("slow", "forks a pool worker in a Python of its own"),
    "tests/integration/test_reuse_in_one_process.py::"
    "test_libraries_are_reused_across_runs_and_the_process_still_exits_cleanly":
        ("slow", "runs in a Python of its own"),
    "tests/integration/test_study_replay.py::test_a_replayed_point_equals_its_row_of_the_study_bit_for_bit":
        ("slow", "forks workers, 4 s"),
    # ---- unit ------------------------------------------------------------------------------------------------
    "tests/unit/test_bench_optimum.py": ("slow", "solves the optimum (CasADi + IPOPT), 1.5-2.5 s a test"),
    "tests/unit/test_bench_planners.py::test_global_limits_are_torque_feasible_anywhere_with_full_load":
        ("slow", "1-1.7 s"),
    "tests/unit/test_bench_report.py::test_bench_command_on_a_short_move": ("slow", "all of nmtf bench, 45 s"),
    "tests/unit/test_compiled_problem.py::test_a_verified_entry_is_found_and_a_damaged_one_rebuilt":
        ("slow", "compiles NMTF+'s problem, 15 s"),
    "tests/unit/test_compiled_problem.py::"
    "test_a_library_casadi_cannot_load_or_of_other_sizes_is_refused_and_the_uncompiled_problem_runs":
        ("slow", "solves NMTF+ uncompiled, 2.4 s"),
    "tests/unit/test_design.py::test_designed_gains_give_a_stable_sampled_coupled_loop":
        ("slow", "18 designs checked, up to 2 s each"),
    "tests/unit/test_design.py::test_nonlinear_arm_started_in_the_box_comes_to_rest_without_saturating":
        ("slow", "8 designs and their closed loops, 1-8 s"),
    "tests/unit/test_design.py::test_no_stable_decentralised_design_at_the_upright_target_at_20_ms_is_refused":
        ("slow", "searches every PI design, 10 s"),
    "tests/unit/test_design.py::test_jacobi_is_checked_with_its_delay": ("slow", "5 s"),
    "tests/unit/test_design.py::test_a_refusal_names_the_joints_and_a_sample_period_that_works": ("slow", "1.4 s"),
    "tests/unit/test_design.py::test_python_controls_verdict_decides_the_design": ("slow", "1.4 s"),
    "tests/unit/test_design.py::test_a_box_inside_the_end_games_reach_is_refused": ("slow", "1 s"),
    "tests/unit/test_design.py::test_a_design_is_remembered_per_process_for_equal_arguments_only":
        ("slow", "designs afresh, 0.5-1.5 s"),
    "tests/unit/test_design.py::test_margins_are_where_the_coupled_loop_goes_unstable": ("slow", "1 s"),
    "tests/unit/test_fast_start.py::test_cached_fmus_builds_once_and_then_reuses_the_file":
        ("slow", "builds its own plant FMU"),
    "tests/unit/test_hardening.py::test_a_plant_step_that_would_take_too_many_substeps_is_refused_with_the_numbers":
        ("slow", "1.8 s"),
    "tests/unit/test_nmtf_plus.py::test_the_uncompiled_problem_gives_the_compiled_solution":
        ("slow", "solves NMTF+ uncompiled, 1 s"),
    "tests/unit/test_nmtf_plus.py::test_ignoring_the_delay_costs_more_than_planning_for_it": ("slow", "1 s"),
    "tests/unit/test_nmtf_plus_robust.py::test_a_dropout_costs_no_more_than_under_the_paper_s_law":
        ("slow", "4 closed loops, 1 s"),
    "tests/unit/test_pi.py::test_no_stable_design_is_refused": ("slow", "searches every PI design, 6 s"),
    "tests/unit/test_pi.py::test_default_config_takes_the_rules_gains_and_box":
        ("slow", "36 designs, one of which searches every design: 6-8 s"),
    "tests/unit/test_random_moves.py::test_a_study_draws_per_group_cdfs_and_the_ratio_against_the_move_size":
        ("slow", "draws a study's figures, 1 s"),
    "tests/unit/test_scenario.py::test_loading_a_scenario_imports_no_fmi_code": ("slow", "starts a Python"),
    "tests/unit/test_sweep_resume.py::test_a_rerun_after_a_code_change_runs_every_point_again":
        ("slow", "forks a study's worker, three times"),
    "tests/unit/test_switching_optimal.py::test_feedback_simulation":
        ("slow", "24 closed loops at 10 us steps, 3-5 s"),
    "tests/unit/test_switching_optimal.py::test_pure_law_chatters_on_the_drift_curve":
        ("slow", "closed loops at 10 us steps, up to 1 s each"),
    "tests/unit/test_verdict.py::test_the_optimum_is_solved_once_per_move_then_read_back":
        ("slow", "solves the optimum, 5 s"),
}


def tier_of(nodeid: str) -> tuple[str, str] | None:
    """The (marker, why) of the most specific :data:`TIERS` entry that holds the test ``nodeid``, or None."""
    path = nodeid.split("::", 1)[0]
    for key in (nodeid.split("[", 1)[0], path):
        if key in TIERS:
            return TIERS[key]
    folders = [key for key in TIERS if key.endswith("/") and path.startswith(key)]
    return TIERS[max(folders, key=len)] if folders else None


@pytest.hookimpl(tryfirst=True)  # before -m deselects by these markers
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        tier = tier_of(item.nodeid)
        if tier is not None:
            item.add_marker(tier[0])


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """PumaPlant.fmu and NmtfController.fmu, built as ``nmtf build-fmus`` builds them: key -> .fmu path."""
    return build_fmus_into(tmp_path_factory.mktemp("fmus"))


@pytest.fixture
def law_study(tmp_path: Path) -> Callable[..., tuple]:
    """``make(moves, payload_mass=(0.0,), never_at_rest=())`` -> (scenario, summaries): NMTF against NMTF+ over
    ``moves`` random moves, each point's summary as ``run_sweep`` gives it, made up (NMTF+ cheaper and sooner),
    the optimum's J_opt 65 N m s and T_opt 0.25 s; the points ``never_at_rest`` did not come to rest."""
    from orchestrator import scenario
    from orchestrator.study import point

    def make(moves: int, payload_mass: tuple[float, ...] = (0.0,), never_at_rest: tuple[int, ...] = ()) -> tuple:
        path = tmp_path / "laws.toml"
        path.write_text(f'name = "laws"\ndescription = "NMTF against NMTF+"\n[random]\nmoves = {moves}\nseed = 1\n'
                        f"payload_mass = {list(payload_mass)}\n"
                        '[sweep]\n"controller.law" = ["nmtf", "nmtf+"]\n')
        s = scenario.load(path)
        points = []
        for i, (a, p) in enumerate(s.iter_points()):
            plus = a["controller.law"] == "nmtf+"
            t, j = (0.3 + 0.01 * i, 70.0 + i) if plus else (0.5 + 0.01 * i, 200.0 + 3 * i)
            points.append({
                "index": i, "assignment": a, "label": scenario.point_label(a), "error": None, "move": point.move_of(p),
                "optimum": {"J_opt": 65.0, "T_opt": 0.25, "J_ratio": j / 65.0, "T_ratio": t / 0.25},
                "metrics": {"time_to_rest": math.nan if i in never_at_rest else t, "cost_to_rest": j,
                            "fuel_to_rest": j - 100 * t, "overshoot_pct": [1.0, 2.0, 3.0],
                            "settling_time_2pct": t - 0.05, "settling_time_half_deg": t - 0.02,
                            "peak_torque_ratio": [1.0, 0.8, 0.5]}})
        return s, points

    return make
