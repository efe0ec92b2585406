"""``python -m pg_modules.app.report``: a report built from real tiny runs of the trainer (a
two-algo, two-seed sweep) checked against their metrics files, failed runs counted, the CLI's
errors, and the statistics (bootstrap intervals, IQM) on their own."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from pg_modules.app import report
from tests.helpers import ROOT

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
ALGOS = ("reinforce", "a2c")
SEEDS = (0, 1)


def _scalar(run: Path, name: str) -> np.ndarray:
    return np.loadtxt(run / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def _read_csv(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as file:
        return {row["label"]: row for row in csv.DictReader(file)}


def _md_rows(path: Path) -> dict[str, list[str]]:
    """The table of report.md: label -> its cells."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|---"))
    rows = {}
    for line in lines[start + 1 :]:
        if not line.startswith("|"):
            break
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        rows[cells[0]] = cells
    return rows


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A real sweep: REINFORCE and A2C on CartPole, seeds 0 and 1, 2,000 frames, two evaluations."""
    folder = tmp_path_factory.mktemp("report") / "sweep"
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train.py"),
            "-m",
            f"algo={','.join(ALGOS)}",
            "env=cartpole",
            f"seed={','.join(map(str, SEEDS))}",
            "total_frames=2000",
            "eval.interval_frames=1000",
            "eval.episodes=2",
            "logger.progress_bar=false",
            f"hydra.sweep.dir={folder}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return folder


def _runs_by_algo(sweep: Path) -> dict[str, list[Path]]:
    runs = sorted(path for path in sweep.iterdir() if (path / ".hydra" / "config.yaml").is_file())
    assert len(runs) == len(ALGOS) * len(SEEDS)
    return {algo: [run for run in runs if f"algo={algo}," in run.name] for algo in ALGOS}


@pytest.fixture(scope="module")
def clean_report(sweep, tmp_path_factory) -> Path:
    """The report of the sweep, through the real command line."""
    out = tmp_path_factory.mktemp("report_out")
    done = subprocess.run(
        [sys.executable, "-m", "pg_modules.app.report", str(sweep), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert done.returncode == 0, done.stderr
    return out


def test_table_matches_metrics_files(sweep, clean_report):
    rows, md = _read_csv(clean_report / "report.csv"), _md_rows(clean_report / "report.md")
    labels = {f"algo={algo}" for algo in ALGOS}
    assert set(rows) == labels and set(md) == labels  # grouped by algo, the seed aggregated over
    assert "Overrides shared by every group: `env=cartpole" in (clean_report / "report.md").read_text()
    for algo, runs in _runs_by_algo(sweep).items():
        label = f"algo={algo}"
        row = rows[label]
        finals = np.array([_scalar(run, "eval/reward_mean")[-1, 1] for run in runs])
        frames = np.array([_scalar(run, "eval/reward_mean")[-1, 0] for run in runs])
        walls = np.array([_scalar(run, "eval/wall_time")[-1, 1] for run in runs])
        assert row["group"].startswith(label + " env=cartpole")
        assert (int(row["runs"]), int(row["failed"]), row["seeds"]) == (len(SEEDS), 0, "0;1")
        assert float(row["reward_mean"]) == pytest.approx(finals.mean())
        assert float(row["reward_iqm"]) == pytest.approx(stats.trim_mean(finals, 0.25))
        assert float(row["reward_mean_ci_low"]) <= finals.mean() <= float(row["reward_mean_ci_high"])
        assert float(row["reward_mean_ci_low"]) >= finals.min() and float(row["reward_mean_ci_high"]) <= finals.max()
        assert float(row["frames_mean"]) == pytest.approx(frames.mean())
        assert float(row["wall_time_min_mean"]) == pytest.approx(walls.mean() / 60)
        cells = md[label]
        assert cells[1:3] == [str(len(SEEDS)), "0"]
        assert cells[3].startswith(f"{finals.mean():,.1f} [") and cells[4].startswith(f"{stats.trim_mean(finals, 0.25):,.1f} [")
        assert cells[5] == f"{frames.mean():,.0f}"


def _expected_curve(xs, ys):
    """Mean over runs on the union of their x values, each run interpolated within its range."""
    grid = np.unique(np.concatenate(xs))
    means = []
    for point in grid:
        covering = [np.interp(point, x, y) for x, y in zip(xs, ys, strict=True) if x[0] <= point <= x[-1]]
        means.append(np.mean(covering))
    return grid, np.array(means)


def test_curves_png_holds_the_group_means(sweep, clean_report):
    import matplotlib.image

    image = matplotlib.image.imread(clean_report / "curves.png")
    assert image.shape[0] >= 300 and image.shape[1] >= 800
    # the first group's line colour (matplotlib's C0, #1f77b4) is drawn in both panels
    blue = np.all(np.abs(image[..., :3] - np.array([0x1F, 0x77, 0xB4]) / 255) < 0.02, axis=-1)
    half = image.shape[1] // 2
    assert blue[:, :half].sum() > 200 and blue[:, half:].sum() > 200

    runs = report.load_runs(sweep)
    fig = report.plot_curves(runs)
    frames_ax, wall_ax = fig.axes[:2]
    for ax, name, scale in ((frames_ax, None, 1), (wall_ax, "eval/wall_time", 60)):
        lines = ax.get_lines()
        assert [line.get_label().split(" (")[0] for line in lines] == [f"algo={algo}" for algo in ALGOS]
        for line, (_algo, paths) in zip(lines, _runs_by_algo(sweep).items(), strict=True):
            rewards = [_scalar(path, "eval/reward_mean") for path in paths]
            xs = [r[:, 0] if name is None else _scalar(path, name)[:, 1] / scale for r, path in zip(rewards, paths, strict=True)]
            grid, mean = _expected_curve(xs, [r[:, 1] for r in rewards])
            np.testing.assert_allclose(line.get_xdata(), grid)
            np.testing.assert_allclose(line.get_ydata(), mean)
        assert len(ax.collections) == len(ALGOS)  # one band per group


def test_failed_runs_are_counted(sweep, tmp_path):
    mixed = tmp_path / "mixed"
    shutil.copytree(sweep, mixed)
    by_algo = _runs_by_algo(mixed)
    # a run whose status.json says failed
    shutil.copytree(by_algo["reinforce"][0], mixed / "4_status_failed")
    (mixed / "4_status_failed" / "status.json").write_text(json.dumps({"status": "failed", "error": "boom"}))
    # a run without evaluation rows
    shutil.copytree(by_algo["a2c"][0], mixed / "5_no_eval")
    (mixed / "5_no_eval" / "logs" / "scalars" / "eval" / "reward_mean.csv").write_text("")
    # a run the sweep summary lists failed, and a failed job whose folder is missing
    shutil.copytree(by_algo["a2c"][1], mixed / "6_summary_failed")
    with open(mixed / "sweep_summary.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["job", "overrides", "status", "result", "error", "run_dir"])
        for job, path in enumerate(sorted(by_algo["reinforce"] + by_algo["a2c"])):
            writer.writerow([job, "", "completed", "1.0", "", str(path)])
        writer.writerow([6, "algo=a2c env=cartpole seed=1", "failed", "", "TrainingDiverged", str(mixed / "6_summary_failed")])
        ppo = "algo=ppo env=cartpole seed=0 total_frames=2000 eval.interval_frames=1000 eval.episodes=2 logger.progress_bar=False"
        writer.writerow([7, ppo, "failed", "", "killed", str(mixed / "7_gone")])

    out = tmp_path / "out"
    assert report.main([str(mixed), "--out", str(out)]) == 0
    rows = _read_csv(out / "report.csv")
    counts = {label: (int(row["runs"]), int(row["failed"])) for label, row in rows.items()}
    assert counts == {"algo=reinforce": (2, 1), "algo=a2c": (2, 2), "algo=ppo": (0, 1)}
    # the failed copies change no statistic of the successful runs
    for algo, runs in by_algo.items():
        finals = [_scalar(run, "eval/reward_mean")[-1, 1] for run in runs]
        assert float(rows[f"algo={algo}"]["reward_mean"]) == pytest.approx(np.mean(finals))
    assert rows["algo=ppo"]["reward_mean"] == "nan"
    text = (out / "report.md").read_text()
    failed = text.split("## Failed runs", 1)[1]
    assert failed.count("\n- ") == 4
    assert "boom" in failed and "no eval rows" in failed and "TrainingDiverged" in failed and "no run folder" in failed
    assert _md_rows(out / "report.md")["algo=ppo"][1:4] == ["0", "1", "—"]
    assert (out / "curves.png").stat().st_size > 10_000
    # one run folder of the sweep: its own summary row applies, the sweep's other jobs do not
    (only,) = report.load_runs(mixed / "6_summary_failed")
    assert only.failed and "TrainingDiverged" in only.reason
    assert [run.failed for run in report.load_runs(by_algo["a2c"][1])] == [False]


def test_cli_errors_are_one_line(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder, message in ((tmp_path / "missing", "no such folder"), (empty, "no runs found")):
        done = subprocess.run(
            [sys.executable, "-m", "pg_modules.app.report", str(folder)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            env=ENV,
        )
        assert done.returncode == 2
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("report: ") and message in lines[0], done.stderr
    assert not (empty / "report.md").exists()


# ----------------------------------------------------------------------------- statistics
def test_iqm_is_scipy_trim_mean():
    rng = np.random.default_rng(1)
    for n in (1, 4, 5, 10, 33):
        x = rng.normal(size=n)
        assert report.iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))
    assert report.iqm([1, 2, 3, 4, 100]) == 3.0


def test_bootstrap_ci_contains_the_estimate_and_narrows():
    rng = np.random.default_rng(2)
    widths = []
    for n in (5, 50, 500):
        x = rng.normal(10.0, 2.0, size=n)
        low, high = report.bootstrap_ci(x)
        assert low <= x.mean() <= high
        ilow, ihigh = report.bootstrap_ci(x, report.iqm)
        assert ilow <= report.iqm(x) <= ihigh
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]
    assert widths[2] == pytest.approx(2 * 1.96 * 2.0 / np.sqrt(500), rel=0.25)  # the normal interval's width
    assert report.bootstrap_ci([3.0]) == (3.0, 3.0)
    assert all(np.isnan(report.bootstrap_ci([])))


def test_bootstrap_is_deterministic_for_a_seed():
    x = np.random.default_rng(3).normal(size=20)
    assert report.bootstrap_ci(x, seed=5) == report.bootstrap_ci(x, seed=5)
    assert report.bootstrap_ci(x, seed=5) != report.bootstrap_ci(x, seed=6)
    # the curve band resamples as bootstrap_ci does: where all runs cover a point, the same interval
    values = np.stack([x, x + 1.0], axis=1)  # [runs, points]
    mean, low, high = report.curve_band(values, seed=5)
    np.testing.assert_allclose(mean, values.mean(axis=0))
    assert (low[0], high[0]) == pytest.approx(report.bootstrap_ci(x, seed=5))
    again = report.curve_band(values, seed=5)
    for first, second in zip((mean, low, high), again, strict=True):
        np.testing.assert_array_equal(first, second)


def test_stratified_bootstrap_resamples_within_tasks():
    # two tasks on very different scales: a stratified resample keeps one run of each scale per draw
    x = np.stack([np.arange(10.0), 1000.0 + np.arange(10.0)], axis=1)
    low, high = report.bootstrap_ci(x)
    assert low <= x.mean() <= high and high - low < 10


def test_grouping_ignores_seed_and_bookkeeping():
    key = report.group_key(
        [
            "seed=3",
            "env=cartpole",
            "algo=a2c",
            "logger.progress_bar=False",
            "device=cpu",
            "threads=1",
            "checkpoint.interval_frames=0",
            "resume=x",
            "+hydra.job.name=y",
        ]
    )
    assert key == ("algo=a2c", "env=cartpole")
    assert report.group_key(["algo=a2c", "env=cartpole"]) == report.group_key(["env=cartpole", "algo=a2c"])
    assert report.Run(Path("r"), ["seed=1"]).label == "default"


# ------------------------------------------------------------------------------ bad inputs
def _fake_run(folder: Path, name: str, seed: int = 0, rewards=(10.0, 20.0)) -> Path:
    """A run folder as the trainer leaves it (config, overrides, eval rows, wall times), written by hand."""
    run = folder / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text(f"seed: {seed}\n")
    (run / ".hydra" / "overrides.yaml").write_text(f"- algo=a2c\n- seed={seed}\n")
    scalars = run / "logs" / "scalars"
    for part in ("eval", "train"):
        (scalars / part).mkdir(parents=True)
        (scalars / part / "wall_time.csv").write_text(
            "".join(f"{1000 * (i + 1)},{60.0 * (i + 1)}\n" for i in range(len(rewards)))
        )
    (scalars / "eval" / "reward_mean.csv").write_text("".join(f"{1000 * (i + 1)},{r}\n" for i, r in enumerate(rewards)))
    return run


def _report(folder: Path, capsys, monkeypatch) -> tuple[dict[str, dict[str, str]], list[str]]:
    """report.main on ``folder`` (no curves.png: it takes a second): report.csv's rows and
    report.md's failed-run lines (its own output checked)."""
    monkeypatch.setattr(report.cli, "plot_curves", lambda *args, **kwargs: None)
    out = folder / "out"
    assert report.main([str(folder), "--out", str(out), "--reps", "50"]) == 0
    assert capsys.readouterr().err == ""
    text = (out / "report.md").read_text()
    failed = text.split("## Failed runs", 1)[1] if "## Failed runs" in text else ""
    return _read_csv(out / "report.csv"), [line for line in failed.splitlines() if line.startswith("- ")]


@pytest.mark.parametrize(
    "name, garbage, why",
    [
        ("eval/reward_mean.csv", bytes(range(1, 256)) * 4, "binary: not UTF-8 text"),
        ("eval/reward_mean.csv", b"\x00" * 512, "NUL bytes: not a text CSV"),
        ("eval/reward_mean.csv", b"1000,10.0\n2000,20.0\n\x00\x00\x00\x00", "NUL bytes: not a text CSV"),
        ("eval/wall_time.csv", b"\xff\xfe\x00garbage", "NUL bytes: not a text CSV"),
    ],
)
def test_an_unreadable_scalar_csv_fails_its_run_in_one_line(tmp_path, capsys, monkeypatch, name, garbage, why):
    _fake_run(tmp_path, "0_seed=0", rewards=(5.0, 30.0))
    bad = _fake_run(tmp_path, "1_seed=1", seed=1)
    path = bad / "logs" / "scalars" / name
    path.write_bytes(garbage)
    rows, failed = _report(tmp_path, capsys, monkeypatch)
    assert failed == [f"- `../1_seed=1` (algo=a2c): logs/scalars/{name} unreadable ({why})"]
    assert (rows["algo=a2c"]["runs"], rows["algo=a2c"]["failed"], rows["algo=a2c"]["reward_mean"]) == ("1", "1", "30.0")
    assert path.read_bytes() == garbage


@pytest.mark.parametrize(
    "garbage, reason",
    [
        (b"{not json", "status.json unreadable (not JSON)"),
        (bytes(range(256)), "status.json unreadable (not JSON)"),
        (b"", "status.json unreadable (not JSON)"),
        (b"[1, 2]", "status.json unreadable (not a status record: a JSON list)"),
        (b'"completed"', "status.json unreadable (not a status record: a JSON string)"),
        (b"null", "status.json unreadable (not a status record: a JSON null)"),
        (b'{"status": "weird"}', "status.json: unknown status 'weird'"),
        (b'{"status": ["completed"]}', "status.json: unknown status ['completed']"),
        (b'{"result": 3.0}', "status.json: no status"),
        (
            b'{"status": "interrupted", "error": "SIGINT: interrupted at frame 2000"}',
            "status.json: interrupted (SIGINT: interrupted at frame 2000)",
        ),
    ],
)
def test_a_status_json_that_is_not_a_completed_record_fails_its_run(tmp_path, capsys, monkeypatch, garbage, reason):
    _fake_run(tmp_path, "0_seed=0", rewards=(5.0, 30.0))
    bad = _fake_run(tmp_path, "1_seed=1", seed=1)
    (bad / "status.json").write_bytes(garbage)
    rows, failed = _report(tmp_path, capsys, monkeypatch)
    assert failed == [f"- `../1_seed=1` (algo=a2c): {reason}"]
    assert (rows["algo=a2c"]["runs"], rows["algo=a2c"]["failed"], rows["algo=a2c"]["reward_mean"]) == ("1", "1", "30.0")
    assert (bad / "status.json").read_bytes() == garbage


def test_a_summary_counts_each_job_at_its_latest_row(tmp_path, capsys, monkeypatch):
    from pg_modules.app.sweeps import append_row

    first, second = _fake_run(tmp_path, "0_seed=0"), _fake_run(tmp_path, "1_seed=1", seed=1)
    gone, lost = tmp_path / "2_seed=2", tmp_path / "3_seed=3"
    summary = tmp_path / "sweep_summary.csv"
    summary.write_text(  # the first invocation, written before the invocation column
        "job,overrides,status,result,error,run_dir\n"
        f"0,algo=a2c seed=0,failed,,refused,{first}\n"
        f"1,algo=a2c seed=1,completed,20.0,,{second}\n"
        f"2,algo=a2c seed=2,failed,,killed,{gone}\n"
        f"3,algo=a2c seed=3,failed,,killed,{lost}\n"
    )
    for job, path, status, error in (
        (0, first, "completed", ""),
        (2, gone, "completed", ""),
        (3, lost, "failed", "killed again"),
    ):
        append_row(
            summary,
            {
                "job": job,
                "overrides": f"algo=a2c seed={job}",
                "status": status,
                "result": "",
                "error": error,
                "run_dir": path,
                "invocation": 2,
            },
        )
    rows, failed = _report(tmp_path, capsys, monkeypatch)
    assert failed == ["- `../3_seed=3` (algo=a2c): sweep_summary.csv: failed (killed again); no run folder"]
    assert (rows["algo=a2c"]["runs"], rows["algo=a2c"]["failed"]) == ("2", "1")


def test_bad_arguments_are_one_line_each(tmp_path, capsys):
    folder = _fake_run(tmp_path, "run")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    help_hint = " (python -m pg_modules.app.report --help)"
    cases = [
        ([], report.USAGE),
        (["--out", str(tmp_path / "o")], report.USAGE),
        ([str(tmp_path / "missing")], f"report: no such folder: {tmp_path / 'missing'}"),
        ([str(a_file)], f"report: not a folder: {a_file} (give a run or sweep folder)"),
        ([str(folder), "--out", str(a_file)], f"report: --out {a_file}: not a folder"),
        ([str(folder), "--reps", "0"], "report: argument --reps: 0: must be at least 1" + help_hint),
        ([str(folder), "--reps", "many"], "report: argument --reps: 'many' is not a whole number" + help_hint),
        ([str(folder), "--seed", "-1"], "report: argument --seed: -1: must be at least 0" + help_hint),
        ([str(folder), "--reps"], "report: argument --reps: expected one argument" + help_hint),
        ([str(folder), "--bogus"], "report: unrecognized arguments: --bogus" + help_hint),
    ]
    for argv, line in cases:
        assert report.main(argv) == 2, argv
        captured = capsys.readouterr()
        assert (captured.out, captured.err.splitlines()) == ("", [line]), argv
    assert sorted(path.name for path in folder.iterdir()) == [".hydra", "logs"]  # nothing written
    assert a_file.read_text() == "x"


def test_report_without_a_folder_is_one_line():
    done = subprocess.run(
        [sys.executable, "-m", "pg_modules.app.report"], cwd=ROOT, capture_output=True, text=True, timeout=60, env=ENV
    )
    assert (done.returncode, done.stdout, done.stderr.splitlines()) == (
        2,
        "",
        ["report: give one or more run or sweep folders, e.g. python -m pg_modules.app.report multirun/2026-12-21/10-00-00"],
    )
