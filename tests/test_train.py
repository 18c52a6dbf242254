"""train_coxq.py and the trainer: config validation, smoke runs of every algo, the metrics
table, determinism, and exact resume after SIGKILL."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from sigkill_resume import assert_resume_after_sigkill_matches
from toy_run import SMOKE_RUN, compose_config, run_and_close, tiny

from coxq_torchrl.configs.validation import schema_for, validate_config
from coxq_torchrl.trainers import METRICS, ConfigError, Trainer, builders, metrics_table_markdown
from coxq_torchrl.trainers.metrics import COST_FLOOR_METRICS, SHIELD_METRICS

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"
ALGOS = ["coxq", "tqc_lag", "orac", "sac_lag", "cal"]

# ---------------------------------------------------------------------------- config


@pytest.mark.parametrize("algo", ALGOS)
def test_every_algo_config_validates(algo):
    plain = validate_config(compose_config(f"algo={algo}"))
    assert plain["algo"]["name"] == algo


def test_defaults_are_the_paper_velocity_setting():
    cfg = validate_config(compose_config())
    assert cfg["env"]["name"] == "SafetyHopperVelocity-v1"
    env = cfg["env"]
    assert (env["episode_cost_limit"], env["horizon"], env["gamma"]) == (25, 1000, 0.99)
    algo = cfg["algo"]
    assert (algo["num_qvalue_nets"], algo["num_quantiles"]) == (5, 25)
    assert algo["top_quantiles_to_drop_per_net"] == 2
    assert algo["bottom_cost_quantiles_to_drop_per_net"] == 5
    assert algo["exploration"]["mode"] == "cox" and algo["exploration"]["budget"]["enabled"]
    assert cfg["optim"]["batch_size"] == 256 and cfg["collector"]["warmup_frames"] == 10000
    assert builders.q_cost_limit(cfg) == pytest.approx(2.5)


def test_navigation_preset():
    cfg = validate_config(compose_config("preset=navigation"))
    assert cfg["env"]["episode_cost_limit"] == 10.0 and cfg["env"]["gamma"] == 0.975
    assert cfg["algo"]["num_quantiles"] == 32 and cfg["algo"]["multiplier"] == "linear"
    assert cfg["algo"]["cost_target_action"] == "mean" and cfg["algo"]["fixed_alpha"]
    assert cfg["optim"]["lr_lambda"] == 5e-4  # a preset overrides config.yaml's own keys


def test_command_line_beats_the_preset():
    cfg = validate_config(compose_config("env=ToyHazard-v0", "preset=toy", "frames=1236"))
    assert cfg["frames"] == 1236 and cfg["collector"]["num_envs"] == 4


PRESET_ENVS = {"none": "SafetyHopperVelocity-v1", "toy": "ToyHazard-v0",
               "speed_limit": "SpeedLimit1D-v0", "navigation": "SafetyPointGoal1-v0",
               "driving": "SmartsTJunction-v0"}


@pytest.mark.parametrize("preset", list(PRESET_ENVS))
@pytest.mark.parametrize("algo", [*ALGOS, "orac_authors", "cppo_pid"])
def test_every_algo_validates_with_every_preset(algo, preset):
    plain = validate_config(compose_config(f"algo={algo}", f"preset={preset}",
                                           f"env={PRESET_ENVS[preset]}"))
    assert plain["algo"]["name"] == algo


@pytest.mark.parametrize("algo", [*ALGOS, "cppo_pid"])
def test_schema_matches_the_yaml_keys(algo):
    # The YAML files set every key of the schema (validation refuses a missing one) and the
    # validated config holds exactly the sections its loss reads.
    composed = validate_config(compose_config(f"algo={algo}"))

    def keys(tree, prefix=""):
        out = set()
        for k, v in tree.items():
            if isinstance(v, dict) and k != "kwargs":
                out |= keys(v, prefix + k + ".")
            else:
                out.add(prefix + k)
        return out

    assert keys(composed) == keys(schema_for(composed["algo"]["loss"]))


@pytest.mark.parametrize(
    "override, message",
    [
        ("+foo=1", r"unknown config key\(s\) \['foo'\]"),
        ("+optim.momentum=0.9", r"unknown config key\(s\) \['optim.momentum'\]"),
        ("optim.batch_size=0", r"'optim.batch_size' must be an integer >= 1, got 0"),
        ("frames=-5", r"'frames' must be an integer >= 1, got -5"),
        ("collector.num_envs=0", r"'collector.num_envs' must be an integer >= 1"),
        ("env.episode_cost_limit=-1",
         r"'env.episode_cost_limit' must be null or a finite number in \[0, inf\], got -1"),
        ("env.gamma=1.0", r"'env.gamma' must be null or a finite number in \[0, 1\)"),
        ("env.name=Nope-v0", r"'env.name': unknown env name 'Nope-v0'. Valid names: .*ToyHazard"),
        ("algo.name=ppo", r"'algo.name' must be one of \['coxq'"),
        ("algo.top_quantiles_to_drop_per_net=25",
         r"algo.top_quantiles_to_drop_per_net x nets = 125 drops every one of the 5 x 25"),
        ("algo.bottom_cost_quantiles_to_drop_per_net=30",
         r"cost_quantiles_to_drop_per_net x nets = 150"),
        ("algo.cvar_fraction=0", r"'algo.cvar_fraction' must be a finite number in \(0, 1\]"),
        ("algo.exploration.mode=greedy", r"'algo.exploration.mode' must be one of"),
        ("collector.frames_per_batch=3", r"frames_per_batch=3 must be a multiple of"),
        ("optim.tau=2", r"'optim.tau'"),
        ("logger.backend=mlflow", r"'logger.backend' must be one of"),
        ("algo.exploration.budget.delta_init=7",
         r"algo.exploration.budget.delta_init must be in \[delta_min=0.0, delta_max=6.0\]"),
    ],
)
def test_bad_config_is_rejected_with_key_and_value(override, message):
    extra = ["collector.num_envs=2"] if "frames_per_batch" in override else []
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config(override, *extra))


def test_validation_happens_before_any_env_is_built(monkeypatch, tmp_path):
    def fail(*args, **kwargs):
        raise AssertionError("an env was built before validation")

    monkeypatch.setattr(builders, "make_train_env", fail)
    with pytest.raises(ConfigError, match="optim.batch_size"):
        Trainer(compose_config("optim.batch_size=-1"), tmp_path)


def test_script_reports_config_errors_cleanly(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "optim.batch_size=0", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode != 0
    assert "invalid config: config key 'optim.batch_size' must be an integer >= 1" in proc.stderr


def test_rejected_config_leaves_no_run_directory(tmp_path):
    # hydra's default run dir is outputs/<date>/<time> under the working directory.
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "env=ToyHazard-v0", "optim.tau=2"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "invalid config: " in proc.stderr and "'optim.tau'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == [], "a rejected config created files"


# ---------------------------------------------------------------------------- smoke


def _run_script(args, cwd, timeout=240):
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True,
        timeout=timeout, env=env,
    )


@pytest.mark.parametrize("algo", ALGOS)
def test_script_smoke_on_the_toy(algo, tmp_path):
    proc = _run_script(
        [f"algo={algo}", *SMOKE_RUN, "frames=60", "collector.warmup_frames=20",
         "eval.every_frames=60", "logger.backend=", f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 60 frames" in proc.stdout + proc.stderr


def test_script_smoke_on_mujoco(tmp_path):
    proc = _run_script(
        ["env=SafetyHopperVelocity-v1", "frames=48", "collector.warmup_frames=16",
         "collector.num_envs=2", "collector.frames_per_batch=2", "eval.every_frames=48",
         "eval.episodes=1", "algo.num_qvalue_nets=2", "algo.hidden=[16,16]",
         "optim.batch_size=8", "logger.backend=", "progress_bar=false",
         f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 48 frames" in proc.stdout + proc.stderr


def test_multiprocess_collection_with_weight_sync(tmp_path):
    cfg = tiny("coxq", "collector.workers=2", "collector.frames_per_batch=4", "frames=200",
               "logger.backend=")
    trainer = run_and_close(Trainer(cfg, tmp_path))
    history = trainer.history
    assert trainer.frames == 200 and trainer.updates > 0
    rows = [r for r in history if "cox/eta_mean" in r]
    assert rows, "the exploration module ran in the worker processes"


def test_collector_workers_share_one_delta_logged_and_checkpointed(tmp_path):
    # Each worker env used to adapt its own δ while the main process logged and checkpointed
    # a budget that never saw a transition (cox/delta stayed at e).
    cfg = tiny("coxq", "collector.workers=2", "collector.frames_per_batch=4", "frames=200",
               "logger.backend=", "eval.every_frames=0", "algo.exploration.budget.lr=1e-2")
    trainer = run_and_close(Trainer(cfg, tmp_path))
    history = trainer.history
    deltas = {row["frames"]: row["cox/delta"] for row in history if "cox/delta" in row}
    init = cfg["algo"]["exploration"]["budget"]["delta_init"]
    assert deltas[40] == pytest.approx(init, abs=1e-12)  # warm-up: δ frozen
    assert all(abs(d - init) > 1e-3 for f, d in deltas.items() if f > 40)
    budget = trainer._budget
    # One adaptation: the main budget saw every transition, one Adam step after the warm-up.
    assert budget.collected == 200 and budget._adam_t.item() == 200 - 40
    assert deltas[200] == budget.delta
    resumed = Trainer(tiny("coxq", "collector.workers=2", "collector.frames_per_batch=4",
                           "frames=240", "logger.backend=", "eval.every_frames=0",
                           "algo.exploration.budget.lr=1e-2", f"checkpoint.resume={tmp_path}"),
                      tmp_path / "unused")
    try:
        assert resumed._budget.delta == budget.delta and resumed._budget.collected == 200
    finally:
        resumed.close()


def test_compiled_update_runs(tmp_path):
    cfg = tiny("coxq", "optim.compile=true", "frames=120", "logger.backend=",
               "eval.every_frames=0")
    history = run_and_close(Trainer(cfg, tmp_path)).history
    losses = [r["loss/qvalue"] for r in history if "loss/qvalue" in r]
    assert losses and all(math.isfinite(v) for v in losses)


# ---------------------------------------------------------------------------- metrics


def test_metrics_doc_is_the_table():
    doc = (REPO / "docs" / "METRICS.md").read_text()
    assert metrics_table_markdown() in doc
    documented = {line.split("`")[1] for line in doc.splitlines() if line.startswith("| `")}
    assert documented == set(METRICS)


@pytest.mark.parametrize("algo", ["coxq", "coxq_pid", "coxq_shield", "coxq_ledger"])
def test_a_run_logs_exactly_the_documented_metrics(tmp_path, algo):
    trainer = run_and_close(Trainer(tiny(algo, "logger.backend=csv"), tmp_path))
    history = trainer.history
    logged = {k for row in history for k in row if k != "frames"}
    # The cost floor's two metrics only where it is on (algo=coxq_pid), the shield's only where
    # that is (algo=coxq_shield, algo=coxq_ledger).
    expected = set(METRICS) - (set() if algo == "coxq_pid" else COST_FLOOR_METRICS) - (
        set() if algo in ("coxq_shield", "coxq_ledger") else SHIELD_METRICS)
    assert logged == expected
    csv_names = {
        str(p.relative_to(next((tmp_path / "logs").glob("*/scalars"))))[: -len(".csv")]
        for p in (tmp_path / "logs").rglob("*.csv")
    }
    assert csv_names == expected
    last = [row for row in history if "train/cost_rate" in row][-1]
    assert last["train/cost_rate"] == pytest.approx(last["train/cumulative_cost"] / last["frames"])
    assert last["train/budget_cumulative"] == pytest.approx(2.0 * last["train/episodes"])


# ---------------------------------------------------------------------------- determinism


def _losses(history):
    return [
        (row["frames"], tuple(row[k] for k in sorted(row) if k.startswith("loss/")))
        for row in history
        if "loss/qvalue" in row
    ]


def test_same_seed_same_losses_for_200_updates(tmp_path):
    overrides = ["frames=259", "collector.warmup_frames=60", "collector.num_envs=1",
                 "collector.frames_per_batch=1", "logger.log_every_frames=1",
                 "eval.every_frames=0", "logger.backend="]
    runs = []
    for i in range(2):
        trainer = Trainer(tiny("coxq", *overrides), tmp_path / str(i))
        try:
            runs.append(_losses(trainer.run()))
        finally:
            trainer.close()
        assert trainer.updates == 200
    assert len(runs[0]) == 200
    assert runs[0] == runs[1]
    other = Trainer(tiny("coxq", *overrides, "seed=1"), tmp_path / "other")
    try:
        assert _losses(other.run()) != runs[0]
    finally:
        other.close()


# ---------------------------------------------------------------------------- resume


def test_resume_after_sigkill_matches_an_uninterrupted_run(tmp_path):
    args = [*SMOKE_RUN, "frames=1200", "collector.warmup_frames=100",
            "checkpoint.every_frames=300", "eval.every_frames=300", "logger.log_every_frames=50"]
    assert_resume_after_sigkill_matches(args, tmp_path, _run_script, frames=1200, wait_s=180)


def test_resume_rejects_a_different_algo(tmp_path):
    run_and_close(Trainer(tiny("coxq", "checkpoint.every_frames=120", "logger.backend="), tmp_path))
    with pytest.raises(ConfigError, match=r"differing keys: .*algo.exploration.mode: checkpoint "
                                          r"'cox', requested 'optimistic'; algo.name: "
                                          r"checkpoint 'coxq', requested 'orac'"):
        Trainer(tiny("orac", f"checkpoint.resume={tmp_path}"), tmp_path / "other")


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint found"):
        Trainer(tiny("coxq", f"checkpoint.resume={tmp_path}"), tmp_path / "x")


def test_missing_logger_package_is_a_config_error(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    with pytest.raises(ConfigError, match=r"logger.backend='wandb' needs the 'wandb' package"):
        validate_config(compose_config("logger.backend=wandb"))


def test_memmap_replay_checkpoints_and_resumes(tmp_path):
    extra = ["replay.memmap=true", "checkpoint.every_frames=120", "logger.backend=",
             "eval.every_frames=0"]
    run_and_close(Trainer(tiny("coxq", *extra), tmp_path))
    assert (tmp_path / "replay_memmap").is_dir()
    resumed = Trainer(tiny("coxq", *extra, "frames=300", f"checkpoint.resume={tmp_path}"),
                      tmp_path / "unused")
    try:
        assert resumed.frames == 240 and len(resumed.replay) == 240
        resumed.run()
    finally:
        resumed.close()
    assert resumed.frames == 300


def test_driving_exploration_options_validate_and_reach_the_module(tmp_path):
    cfg = validate_config(compose_config("algo.exploration.mgda=always",
                                         "algo.exploration.rising_step=zero"))
    assert cfg["algo"]["exploration"]["mgda"] == "always"
    with pytest.raises(ConfigError, match=r"'algo.exploration.mgda' must be one of"):
        validate_config(compose_config("algo.exploration.mgda=often"))
    # The driving preset composes with every algo (the options only act in mode=cox).
    for algo in ALGOS:
        validate_config(compose_config(f"algo={algo}", "preset=driving"))
    trainer = Trainer(tiny("coxq", "algo.exploration.mgda=always",
                           "algo.exploration.rising_step=zero", "frames=60",
                           "logger.backend=", "eval.every_frames=0"), tmp_path)
    try:
        assert (trainer.policy.mgda, trainer.policy.rising_step) == ("always", "zero")
    finally:
        trainer.close()
