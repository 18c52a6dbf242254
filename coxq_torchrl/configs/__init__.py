"""The hydra configs of ``train_coxq``: ``config.yaml`` and its groups (``env/``, ``algo/``,
``algo_run/``, ``preset/``).

They ship inside the package, so the ``train_coxq`` console script and ``python -m
coxq_torchrl.train`` find them from any directory, installed or editable. For hydra's compose
API::

    from hydra import compose, initialize_config_dir
    from coxq_torchrl.configs import CONFIG_DIR

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", ["env=ToyHazard-v0"])

``config.yaml`` extends ``train_schema``, the typed schema of :mod:`coxq_torchrl.configs.schema`
(its dataclasses document every section); importing this package stores it in hydra's
``ConfigStore``.
"""

from pathlib import Path

from coxq_torchrl.configs.schema import register_configs

__all__ = ["CONFIG_DIR", "register_configs"]

CONFIG_DIR = Path(__file__).resolve().parent
