"""Evaluating trained policies: deterministic episodes, the ``coxq-eval`` and
``coxq-eval-driving`` commands and their videos."""
