"""A run's policy checkpoint (``policy/``): the learners' final state of a
:class:`~jaxlrl.pipeline.plan.PlanResult`, with the tasks, their start states and the hashes
of the config fields they were trained under (:meth:`RunDir.config_fields`), written and
read through :func:`jaxlrl.rl.save_policy` / :func:`jaxlrl.rl.load_policy` in the folder a
:class:`~jaxlrl.pipeline.rundir.RunDir` names."""

from __future__ import annotations

from jaxlrl import rl
from jaxlrl.pipeline.plan import PlanResult
from jaxlrl.pipeline.rundir import RunDir

__all__ = ["load_policy", "policy_config_fields", "save_policy"]


def save_policy(run: RunDir, result: PlanResult) -> None:
    """Writes ``result``'s learners (Q-tables, curves, paths), tasks, start states and the
    run's config field hashes to ``run.policy_dir``."""
    rl.save_policy(
        run.policy_dir,
        result.batch,
        result.learner_config,
        list(result.tasks),
        extra={
            "task_file": result.task_file.to_dict(),
            "start_states": [int(s) for s in result.start_states],
            "config_fields": run.config_fields(),
        },
    )


def load_policy(run: RunDir) -> rl.BatchResult:
    """The final learner state in ``run.policy_dir``."""
    batch, _, _ = rl.load_policy(run.policy_dir)
    return batch


def policy_config_fields(run: RunDir) -> dict[str, str] | None:
    """The config field hashes the policy in ``run.policy_dir`` recorded (``None``: a policy
    written before it recorded them)."""
    _, _, meta = rl.load_policy(run.policy_dir)
    fields = (meta.get("extra") or {}).get("config_fields") if isinstance(meta, dict) else None
    return fields if isinstance(fields, dict) else None
