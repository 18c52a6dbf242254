"""The hydra configs of ``train_coxq``: ``config.yaml`` and its groups (``env/``, ``algo/``,
``algo_run/``, ``preset/``).

They ship inside the package, so the ``train_coxq`` console script and ``python -m
coxq_torchrl.train`` find them from any directory, installed or editable. For hydra's compose
API::

    from hydra import compose, initialize_config_dir
    from coxq_torchrl.configs import CONFIG_DIR

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", ["env=ToyHazard-v0"])
"""

from pathlib import Path

__all__ = ["CONFIG_DIR"]

CONFIG_DIR = Path(__file__).resolve().parent
