"""Simulated rig frames, datasets in the paper's layout, and the paper's trajectory model.

See ``docs/simulation.md`` for the physical model and its parameters.
"""

from .dataset import (MANIFEST_COLUMNS, SimulationError, check_output_dir, image_seed, level_folder_names, parse_levels,
                      read_manifest, write_dataset)
from .render import SimFrame, encode_jpeg, render_frame
from .scene import DEFAULT_SCENE, SceneConfig

__all__ = [
    "DEFAULT_SCENE", "SimulationError", "check_output_dir", "MANIFEST_COLUMNS", "SceneConfig", "SimFrame", "encode_jpeg",
    "image_seed", "level_folder_names", "parse_levels", "read_manifest", "render_frame", "write_dataset",
]
