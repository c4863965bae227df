"""Stage 2 of DeepGen: a Double DQN shared by all agents (Flax network, optax, replay buffer)."""

from jaxgen._signals import StopRequest, TrainingInterrupted
from jaxgen.dqn.config import DQNConfig
from jaxgen.dqn.losses import double_q_loss, double_q_target, masked_q
from jaxgen.dqn.network import QNetwork, action_scores, apply_q, centre_on_agent, q_network
from jaxgen.dqn.policy import load_policy, q_policy, save_policy
from jaxgen.dqn.runner import TrainingDiverged, TrainResult, latest_checkpoint, run_training
from jaxgen.dqn.train import (
    ChunkMetrics,
    RunnerState,
    Trainer,
    Transition,
    epsilon_schedule,
    make_train,
)

__all__ = [
    "ChunkMetrics",
    "DQNConfig",
    "QNetwork",
    "centre_on_agent",
    "q_network",
    "RunnerState",
    "StopRequest",
    "TrainResult",
    "Trainer",
    "TrainingDiverged",
    "TrainingInterrupted",
    "Transition",
    "action_scores",
    "apply_q",
    "double_q_loss",
    "double_q_target",
    "epsilon_schedule",
    "latest_checkpoint",
    "load_policy",
    "make_train",
    "masked_q",
    "q_policy",
    "run_training",
    "save_policy",
]
