"""Training, evaluation and export for the quadrotor navigation stack.

Importing the package registers the Gymnasium environments ``QuadAvoid-v0`` and
``QuadPlan-v0``; both are thin wrappers over the Rust simulator (``quadsim``).
"""

from train import envs as _envs  # noqa: F401  (registers the environments)
