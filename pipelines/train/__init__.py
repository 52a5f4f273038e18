"""Train stage: behaviour-cloning and goal-conditioned policies from the lake's samples.

ResNet-18 + Concrete Dropout heads (``model``), the paper's loss (``loss``), a seeded JPEG
dataset with per-epoch hindsight goals (``data``), reproducible (DDP-capable) training
(``run``), offline evaluation (``evaluate``), MC inference and the `Policy` object
(``inference``), safetensors checkpoints (``checkpoint``) and export (``export``).
"""

from pipelines.train.config import TrainConfig, load_config, preset
from pipelines.train.evaluate import EvalSummary, evaluate_run
from pipelines.train.inference import MCPolicy
from pipelines.train.run import TrainSummary, load_policy, run_train

__all__ = [
    "TrainConfig",
    "TrainSummary",
    "EvalSummary",
    "MCPolicy",
    "preset",
    "load_config",
    "run_train",
    "evaluate_run",
    "load_policy",
]
