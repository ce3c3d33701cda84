"""Scene-pair data: the layout (scene_pair), the synthetic benchmark (synth), registration and importers."""

from plenoci_ns.data.scene_pair import (
    ScenePair,
    ScenePairError,
    default_split,
    load_transforms,
    read_change_mask,
    split_of,
)

__all__ = ["ScenePair", "ScenePairError", "default_split", "load_transforms", "read_change_mask", "split_of"]
