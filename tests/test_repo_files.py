"""Small defects that stay fixed: licence file, ignored MuJoCo log, results page paths, and no
GLFW "DISPLAY missing" noise from commands that build no dm-control task."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_license_is_mit_with_the_project_as_holder():
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 coxq-torchrl contributors" in text
    assert 'license = "MIT"' in (REPO / "pyproject.toml").read_text()


@pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(),
                    reason="needs the git checkout")
def test_mujoco_log_is_ignored_and_untracked():
    tracked = subprocess.run(["git", "ls-files", "MUJOCO_LOG.TXT"], cwd=REPO,
                             capture_output=True, text=True).stdout
    assert tracked == ""
    ignored = subprocess.run(["git", "check-ignore", "-q", "MUJOCO_LOG.TXT"], cwd=REPO)
    assert ignored.returncode == 0


def test_published_results_hold_no_machine_paths():
    for path in (REPO / "docs").rglob("*"):
        if path.suffix in (".md", ".csv", ".txt"):
            text = path.read_text()
            for bad in ("/work/", "/tmp/", "/root/"):
                assert bad not in text, f"{path.relative_to(REPO)} holds {bad!r}"


def test_results_page_uses_repository_paths_and_speaks_of_the_project():
    text = (REPO / "docs" / "RESULTS.md").read_text()
    for bad in ("/work/", "../", "session", "venv-probe", "this task", "was lent"):
        assert bad not in text, bad
    # Every link resolves from the page's folder.
    for target in re.findall(r"\]\(([^)#\s]+)\)", text):
        if not target.startswith(("http://", "https://")):
            assert (REPO / "docs" / target).exists(), f"RESULTS.md links {target}, not in docs/"
    # Every Markdown file the page names is one of the repository's own. One walk that skips
    # hidden folders (the virtual environment, git's) and the run outputs of results/.
    own = set()
    for root, dirs, files in os.walk(REPO):
        dirs[:] = [d for d in dirs if not d.startswith(".")
                   and not (root == str(REPO) and d in ("results", "outputs", "multirun"))]
        own.update(f for f in files if f.endswith(".md"))
    for name in set(re.findall(r"[\w./-]+\.md\b", text)):
        assert Path(name).name in own, f"RESULTS.md names {name}"


def test_no_glfw_noise_without_a_dm_control_task(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    code = ("import sys, coxq_torchrl.envs; from coxq_torchrl.envs import make_env; "
            "make_env('ToyHazard-v0').rollout(2); "
            "assert 'dm_control.suite' not in sys.modules")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=dict(env, PYTHONPATH=str(REPO)))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "GLFW" not in proc.stderr and "DISPLAY" not in proc.stderr
    proc = subprocess.run([sys.executable, str(REPO / "train_coxq.py"), "optim.batch_size=0",
                           f"hydra.run.dir={tmp_path}"], capture_output=True, text=True,
                          timeout=120, env=dict(env, PYTHONPATH=str(REPO)))
    assert "invalid config" in proc.stderr and "GLFW" not in proc.stderr


CFG_JOB = ["env=ToyHazard-v0", "algo=orac", "--cfg", "job"]


def _check_composed(proc):
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "name: ToyHazard-v0" in proc.stdout and "name: orac" in proc.stdout


def test_console_script_finds_its_configs_from_any_directory(tmp_path):
    # The installed entry point (pip install -e . / make), run where there is no configs folder.
    script = Path(sys.executable).parent / "train_coxq"
    assert script.is_file(), f"{script} is missing: reinstall the package (make setup)"
    proc = subprocess.run([str(script), *CFG_JOB], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    _check_composed(proc)


def test_module_and_root_script_find_the_configs_from_any_directory(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for argv in ([sys.executable, "-m", "coxq_torchrl.train"],
                 [sys.executable, str(REPO / "train_coxq.py")]):
        proc = subprocess.run([*argv, *CFG_JOB], cwd=tmp_path, capture_output=True, text=True,
                              timeout=120, env=env)
        _check_composed(proc)
