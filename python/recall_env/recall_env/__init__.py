"""Serve environments to a Recall run from Python, over Recall's wire protocol
(docs/protocol.md): `python -m recall_env serve --gymnasium Pendulum-v1 --run r1
--connect tcp/127.0.0.1:7447`, or `--class module:Class` for your own."""

from .server import EnvServer
from .tasks import ClassTask, GymnasiumTask, Instance, TaskSpec

__all__ = ["ClassTask", "EnvServer", "GymnasiumTask", "Instance", "TaskSpec"]
