"""nav2goal pipeline stages: ingest -> odometry -> relabel -> train -> evaluate.

Stages never import each other; they meet in the lake (`storage`).
"""

from pipelines.version import PIPELINE_VERSION, code_version

__all__ = ["PIPELINE_VERSION", "code_version"]
