"""The synthetic NYU-style capture generator (the embedded default data source).

``nyud synth --scenes N --seed S -o OUT`` writes procedural indoor scenes as NYU raw dumps
(:mod:`nyud.rawdump` formats), LabelMe/support annotations of up to 3 frames per scene, the exact
ground truth and checkerboard calibration sequences; see docs/synthetic-capture.md.

Modules: :mod:`~nyud.synth.scene` (rooms, objects, support), :mod:`~nyud.synth.rig` (camera
placement, rays, hand-held path, stream timing), :mod:`~nyud.synth.render` (open3d ray casting,
shading), :mod:`~nyud.synth.sensor` (raw depth and RGB models), :mod:`~nyud.synth.annotate`
(LabelMe, support), :mod:`~nyud.synth.calibration`, :mod:`~nyud.synth.generator` (per-scene
pipeline and dask orchestration).
"""

from nyud.synth.generator import SynthConfig, generate, generate_scene, scene_specs

__all__ = ["SynthConfig", "generate", "generate_scene", "scene_specs"]
