"""``python -m coxq_torchrl.analysis``: the ``coxq-plot`` command."""

from coxq_torchrl.analysis.cli import main

if __name__ == "__main__":
    main()
