"""Train COX-Q or a variant: ``python train_coxq.py [hydra overrides]``.

A thin entry point beside the repository's sources; the script itself is
:mod:`coxq_torchrl.train` (also the ``train_coxq`` console script and
``python -m coxq_torchrl.train``), and its configs are ``coxq_torchrl/configs/``.
"""

from coxq_torchrl.train import main

if __name__ == "__main__":
    main()
