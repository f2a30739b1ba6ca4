"""Class names, structure classes and scene types of the synthetic generator.

Every object class is a name of the NYU Depth V2 894-name vocabulary, so the project's class
mappings (894 -> 40 -> 13 -> 4) apply unchanged. The structure class of each name is the one of
Silberman et al.'s ECCV 2012 ``get_object_to_structure_class_map.m`` (thesis section 7.1):
1 ground, 2 structure, 3 furniture, 4 prop; ``tests/test_synth_vocabulary.py`` checks this table
against ``nyu_class_mapping_894.tsv``.
"""

from __future__ import annotations

from nyud.synth.scenetypes import SCENE_TYPE_NAMES

#: structure class (1 ground, 2 structure, 3 furniture, 4 prop) of every class the generator uses
STRUCTURE_CLASS: dict[str, int] = {
    "floor": 1,
    "wall": 2,
    "ceiling": 2,
    "window": 2,
    "counter": 2,
    "whiteboard": 2,
    "table": 3,
    "bed": 3,
    "cabinet": 3,
    "dresser": 3,
    "sofa": 3,
    "bookshelf": 3,
    "desk": 3,
    "chair": 3,
    "night stand": 3,
    "shelves": 3,
    "coffee table": 3,
    "picture": 4,
    "cup": 4,
    "book": 4,
    "bottle": 4,
    "bowl": 4,
    "plate": 4,
    "box": 4,
    "lamp": 4,
    "vase": 4,
    "pillow": 4,
    "clock": 4,
    "television": 4,
    "monitor": 4,
    "keyboard": 4,
    "laptop": 4,
    "mirror": 4,
    "blanket": 4,
    "tissue box": 4,
    "papers": 4,
    "magazine": 4,
    "jar": 4,
    "basket": 4,
    "microwave": 4,
    "pot": 4,
    "remote control": 4,
    "plant": 4,
    "candle": 4,
    "books": 4,
    "blinds": 2,
    "curtain": 2,
    "door": 2,
    "refridgerator": 3,
    "stove": 2,
    "toilet": 3,
    "bathtub": 3,
    "sink": 4,
    "garbage bin": 3,
    "mouse": 4,
    "speaker": 4,
    "bag": 4,
    "shoe": 4,
    "towel": 4,
    "toilet paper": 4,
    "bottle of soap": 4,
    "toy": 4,
    "wardrobe": 3,
    "clothes": 4,
    "range hood": 2,
    "shower curtain": 2,
    "coffee machine": 4,
    "toaster": 4,
    "dish rack": 4,
    "paper towel holder": 4,
    "jacket": 4,
    "air conditioner": 2,
    "cork board": 4,
    "calendar": 4,
    "laundry basket": 4,
    "suitcase": 4,
    "backpack": 4,
}

#: the class-name vocabulary of the truth files (``labels`` are 1-based indices into it)
CLASS_NAMES: tuple[str, ...] = tuple(sorted(STRUCTURE_CLASS))

#: scene types (NYU V2 names, thesis Table 3.2) the generator can build (:mod:`nyud.synth.scenetypes`)
SCENE_TYPES: tuple[str, ...] = SCENE_TYPE_NAMES


def class_label(name: str) -> int:
    """1-based label of ``name`` in :data:`CLASS_NAMES`."""
    return CLASS_NAMES.index(name) + 1
