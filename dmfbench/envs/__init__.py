"""The environment suite: FetchPush, FetchSlide and FetchPickAndPlace variants as registered
gymnasium environments."""

from dmfbench.envs.registry import (
    get_variant,
    list_variants,
    load_variants_file,
    primitives,
    register_builtin,
    register_variant,
    suite_order,
)
from dmfbench.envs.spec import ObjectSpec, ObstacleSpec, SurfaceSpec, VariantError, VariantSpec
from dmfbench.envs.tasks import TASK_SPECS, TaskSpec, get_task, task_title


def __getattr__(name: str) -> object:
    # The env class imports MuJoCo; load it only when asked, so that ``import dmfbench`` stays
    # light and MUJOCO_GL can still be chosen before MuJoCo loads (headless rendering).
    if name == "VariantFetchEnv":
        from dmfbench.envs.fetch import VariantFetchEnv

        return VariantFetchEnv
    raise AttributeError(name)


__all__ = [
    "TASK_SPECS", "ObjectSpec", "ObstacleSpec", "SurfaceSpec", "TaskSpec", "VariantError",
    "VariantFetchEnv", "VariantSpec", "get_task", "get_variant", "list_variants",
    "load_variants_file", "primitives", "register_builtin", "register_variant", "suite_order",
    "task_title",
]
