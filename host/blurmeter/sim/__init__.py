"""Simulated rig frames, datasets in the paper's layout, and the paper's trajectory model.

See ``docs/simulation.md`` for the physical model and its parameters.
"""

from .dataset import (MANIFEST_COLUMNS, VARIED_MANIFEST_COLUMNS, SimulationError, check_output_dir, image_seed, level_folder_names,
                      parse_levels, read_manifest, write_dataset)
from .render import SimFrame, encode_jpeg, render_frame
from .scene import CLASSIC_SCENE, DEFAULT_SCENE, FRAME_EFFECTS, HARSH_SCENE, SceneConfig
from .varied import VARIED_SCENE, VariedScene, draw_rig, render_varied
from .trajectory import (Component, accumulate_image, default_components, helix, parse_components,
                         projection_figure, sample_times, superpose)

__all__ = [
    "CLASSIC_SCENE", "Component", "DEFAULT_SCENE", "FRAME_EFFECTS", "HARSH_SCENE", "MANIFEST_COLUMNS", "SceneConfig", "SimFrame", "SimulationError",
    "accumulate_image", "check_output_dir", "default_components", "encode_jpeg", "helix", "image_seed",
    "level_folder_names", "parse_components", "parse_levels", "projection_figure", "read_manifest",
    "render_frame", "sample_times", "superpose", "write_dataset",
    "VARIED_MANIFEST_COLUMNS", "VARIED_SCENE", "VariedScene", "draw_rig", "render_varied",
]
