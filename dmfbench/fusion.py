"""``import dmfbench.fusion`` keeps working: the public names of :mod:`dmfbench.rl.fusion`."""

from dmfbench.rl.fusion import (
    DMFPolicy,
    DMFSACPolicy,
    FusionLayer,
    GoalSACPolicy,
    GoalTD3Policy,
    NormalizedFusion,
    PrimitiveWeights,
    critic_from_primitive,
    fuse_mlp,
    fusion_of,
    head_from_primitive,
    transfer_parts,
)

__all__ = [
    "DMFPolicy", "DMFSACPolicy", "FusionLayer", "GoalSACPolicy", "GoalTD3Policy",
    "NormalizedFusion", "PrimitiveWeights", "critic_from_primitive", "fuse_mlp", "fusion_of",
    "head_from_primitive", "transfer_parts",
]
