"""Backward-compatible alias of :mod:`coxq_torchrl.analysis` (``coxq-plot``'s old module).

Kept so that ``python -m coxq_torchrl.plot`` and console scripts installed before the move keep
working; new code imports :mod:`coxq_torchrl.analysis`.
"""

from coxq_torchrl.analysis import *  # noqa: F403
from coxq_torchrl.analysis import __all__  # noqa: F401
from coxq_torchrl.analysis.cli import main

if __name__ == "__main__":
    main()
