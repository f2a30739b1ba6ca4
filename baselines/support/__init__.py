"""Physical support inference (thesis chapter 7, section 7.2).

- :mod:`.labels`: ground-truth structure classes and support targets of a frame's regions;
- :mod:`.features`: the frame's features: the shared room's structure-class features
  (Table 7.2, :mod:`nyud.baselines.features.regions`; SIFT bag :mod:`nyud.baselines.features.sift`)
  and the pairwise support features (Table 7.1, with the hallucinated hidden-floor region);
- :mod:`.classifiers`: D_m (structure), D_s (support), the floor classifier, the transition prior;
- :mod:`.energy`: the energy of equations 7.3-7.8 as the LP relaxation of the integer program
  7.9-7.15, solved with OR-Tools GLOP, and the thesis's rounding;
- :mod:`.rules`: the image-plane and structure-class rule baselines of Table 7.3;
- :mod:`.methods`: the six registered baselines.

Structure classes follow nyud's numbering (``mapToNYUSuperClass``): 1 ground, 2 structure,
3 furniture, 4 prop (the thesis text numbers them ground, furniture, prop, structure).
"""

GROUND, STRUCTURE, FURNITURE, PROP = 1, 2, 3, 4
STRUCTURE_CLASSES = (GROUND, STRUCTURE, FURNITURE, PROP)
STRUCTURE_NAMES = {GROUND: "ground", STRUCTURE: "structure", FURNITURE: "furniture", PROP: "prop"}
