"""Evaluating trained policies: deterministic episodes (:mod:`~.episodes`, what the trainer's
periodic evaluation runs), ``coxq-eval`` (:mod:`~.evaluate`, any task), ``coxq-eval-driving``
(:mod:`~.evaluate_driving`, the driving protocol and its scripted baselines) and their videos
(:mod:`~.video`).

Importing this package imports neither torch nor an env: each command imports what it needs
when it runs.
"""

from coxq_torchrl.evaluation.episodes import OUTCOMES, evaluate_episodes, summarise_episodes
from coxq_torchrl.evaluation.evaluate import evaluate_run
from coxq_torchrl.evaluation.evaluate_driving import evaluate_driving

__all__ = ["OUTCOMES", "evaluate_driving", "evaluate_episodes", "evaluate_run",
           "summarise_episodes"]
