"""Scene types: the NYU Depth V2 frequencies (thesis Table 3.2) and how each type is furnished.

:data:`NYU_V2_SCENES` is Table 3.2 (scene class, scenes, labelled frames). A generated set of
``n`` scenes gets its types by largest-remainder apportionment of ``n`` over the table's scene
counts (:func:`scene_type_counts`; ``n = 464`` gives the table exactly), in a seed-shuffled order
(:func:`scene_types_for`). Each type is furnished from a :class:`Template`: furniture (name,
min, max), wall items (name, probability), props on the floor and a room size; rare types share
the template of the nearest common one (a dinette is furnished like a dining room, a printer
room like an office).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: thesis Table 3.2: scene class (NYU scene-id spelling), scenes, labelled frames
NYU_V2_SCENES: tuple[tuple[str, int, int], ...] = (
    ("basement", 1, 7), ("bathroom", 57, 121), ("bedroom", 134, 383), ("bookstore", 3, 36), ("cafe", 1, 5),
    ("classroom", 20, 49), ("computer_lab", 2, 6), ("conference_room", 2, 5), ("dinette", 1, 4),
    ("dining_room", 37, 117), ("exercise_room", 1, 3), ("foyer", 2, 4), ("furniture_store", 2, 27),
    ("home_office", 14, 50), ("home_storage", 1, 5), ("indoor_balcony", 1, 2), ("kitchen", 53, 225),
    ("laundry_room", 1, 3), ("living_room", 77, 221), ("office", 26, 78), ("office_kitchen", 3, 10),
    ("playroom", 7, 31), ("printer_room", 1, 3), ("reception_room", 4, 17), ("student_lounge", 1, 5),
    ("study", 8, 25), ("study_room", 4, 7),
)


@dataclass(frozen=True)
class Template:
    """How a scene type is furnished.

    ``furniture``: (name, min, max) pieces standing on the floor; ``wall``: (name, probability)
    items on the walls (several entries of a name = several chances); ``floor_props``: (min,
    max) small objects on the floor (bags, boxes, bins, shoes, stacked boxes); ``floor_kinds``:
    which ones; ``size``: (min, max) room side (m); ``fillers``: furniture lining the walls in view
    up to ``wall_cover`` of their length, after one ``tall`` piece on most of them; ``wall_clutter``:
    (name, probability) wall items hung last (coats on hooks, calendars, cork boards, air
    conditioners), drawn from the room's second random stream.
    """

    furniture: tuple[tuple[str, int, int], ...]
    wall: tuple[tuple[str, float], ...]
    floor_props: tuple[int, int] = (4, 10)
    floor_kinds: tuple[str, ...] = ("box", "box", "bag", "basket", "shoe", "garbage bin")
    size: tuple[float, float] = (3.0, 6.0)
    fillers: tuple[str, ...] = ("bookshelf", "shelves", "wardrobe", "cabinet", "dresser", "bookshelf")
    wall_cover: tuple[float, float] = (0.65, 0.9)
    tall: tuple[str, ...] = ("bookshelf", "wardrobe", "bookshelf", "wardrobe", "shelves")
    wall_clutter: tuple[tuple[str, float], ...] = (("jacket", 0.35), ("jacket", 0.2), ("calendar", 0.25),
                                                   ("air conditioner", 0.2))


_COMMON_WALL = (("picture", 0.95), ("picture", 0.9), ("picture", 0.8), ("picture", 0.7), ("picture", 0.6),
                ("picture", 0.5), ("picture", 0.4), ("window", 0.85), ("window", 0.35), ("window", 0.1),
                ("door", 0.5), ("clock", 0.4), ("mirror", 0.3), ("shelves", 0.8), ("shelves", 0.6),
                ("shelves", 0.4), ("shelves", 0.3))

TEMPLATES: dict[str, Template] = {
    "bedroom": Template(
        (("bed", 1, 1), ("night stand", 1, 2), ("dresser", 0, 1), ("cabinet", 0, 1), ("desk", 0, 1),
         ("bookshelf", 0, 1), ("chair", 0, 2), ("sofa", 0, 1), ("lamp", 0, 1), ("plant", 0, 1)),
        _COMMON_WALL + (("picture", 0.4), ("mirror", 0.3), ("shelves", 0.35), ("television", 0.6), ("window", 0.3)),
        (6, 14), ("box", "bag", "shoe", "basket", "garbage bin", "toy", "clothes", "laundry basket", "suitcase",
                  "backpack"), (3.0, 5.0),
        ("dresser", "cabinet", "bookshelf", "wardrobe", "desk", "shelves", "wardrobe")),
    "kitchen": Template(
        (("counter", 2, 3), ("refridgerator", 1, 1), ("stove", 0, 1), ("table", 0, 1), ("chair", 0, 3),
         ("garbage bin", 0, 1)),
        (("cabinet", 0.9), ("cabinet", 0.7), ("cabinet", 0.5), ("window", 0.7), ("clock", 0.4), ("picture", 0.3),
         ("door", 0.6), ("shelves", 0.3)),
        (3, 8), ("box", "bag", "basket"), (2.8, 5.0), ("counter", "counter", "cabinet", "shelves"), (0.6, 0.9),
        ("refridgerator", "shelves", "bookshelf"), wall_clutter=(("calendar", 0.3), ("jacket", 0.15))),
    "living_room": Template(
        (("sofa", 1, 2), ("coffee table", 1, 1), ("cabinet", 1, 2), ("bookshelf", 0, 2), ("table", 0, 1),
         ("chair", 1, 3), ("lamp", 0, 1), ("plant", 0, 2)),
        _COMMON_WALL + (("picture", 0.5), ("television", 0.95), ("shelves", 0.3), ("mirror", 0.2), ("window", 0.4)),
        (5, 12), ("box", "bag", "basket", "toy", "shoe"), (3.5, 6.0),
        ("cabinet", "bookshelf", "sofa", "shelves", "dresser", "cabinet", "wardrobe")),
    "bathroom": Template(
        (("toilet", 1, 1), ("sink", 1, 1), ("bathtub", 0, 1), ("cabinet", 0, 1), ("counter", 0, 1),
         ("garbage bin", 0, 1)),
        (("mirror", 0.95), ("towel", 0.9), ("towel", 0.6), ("towel", 0.3), ("cabinet", 0.7), ("shelves", 0.6),
         ("shelves", 0.4), ("picture", 0.4), ("door", 0.6), ("window", 0.4)),
        (1, 5), ("basket", "box", "laundry basket"), (2.0, 3.4), ("cabinet", "shelves", "counter"), (0.4, 0.7), ("shelves",),
        wall_clutter=(("towel", 0.5), ("jacket", 0.15))),
    "office": Template(
        (("desk", 2, 4), ("chair", 2, 4), ("bookshelf", 0, 2), ("cabinet", 1, 2), ("table", 0, 1), ("sofa", 0, 1),
         ("plant", 0, 1), ("garbage bin", 0, 2)),
        (("whiteboard", 0.7), ("picture", 0.5), ("window", 0.8), ("clock", 0.4), ("door", 0.6), ("shelves", 0.3)),
        (5, 12), ("box", "bag", "garbage bin", "backpack"), (3.5, 6.5), ("cabinet", "bookshelf", "desk", "shelves", "cabinet"),
        wall_clutter=(("cork board", 0.5), ("calendar", 0.4), ("jacket", 0.3), ("air conditioner", 0.3))),
    "dining_room": Template(
        (("table", 1, 1), ("chair", 3, 6), ("cabinet", 0, 2), ("dresser", 0, 1), ("plant", 0, 1), ("lamp", 0, 1)),
        _COMMON_WALL + (("picture", 0.5), ("mirror", 0.3), ("window", 0.4)),
        (2, 6), ("box", "bag", "basket"), (3.2, 5.5)),
    "home_office": Template(
        (("desk", 1, 1), ("chair", 1, 2), ("bookshelf", 1, 2), ("cabinet", 0, 1), ("sofa", 0, 1),
         ("garbage bin", 0, 1), ("plant", 0, 1)),
        _COMMON_WALL + (("shelves", 0.5),),
        (5, 12), ("box", "bag", "basket", "garbage bin"), (3.0, 5.0)),
    "study": Template(
        (("desk", 1, 2), ("chair", 1, 2), ("bookshelf", 1, 3), ("table", 0, 1), ("sofa", 0, 1), ("lamp", 0, 1)),
        _COMMON_WALL + (("shelves", 0.5),),
        (4, 10), ("box", "bag", "basket"), (3.0, 5.0)),
    "classroom": Template(
        (("desk", 3, 7), ("chair", 3, 7), ("cabinet", 0, 1), ("bookshelf", 0, 1), ("table", 0, 1)),
        (("whiteboard", 0.9), ("window", 0.9), ("window", 0.5), ("clock", 0.5), ("picture", 0.5), ("door", 0.6)),
        (3, 10), ("bag", "box", "garbage bin"), (5.0, 8.0), ("cabinet", "bookshelf", "desk", "table"),
        (0.3, 0.6), wall_clutter=(("cork board", 0.6), ("calendar", 0.3), ("air conditioner", 0.3))),
    "bookstore": Template(
        (("bookshelf", 3, 6), ("table", 0, 1), ("chair", 0, 1), ("shelves", 0, 2)),
        (("picture", 0.5), ("window", 0.5), ("door", 0.5)),
        (3, 8), ("box", "basket"), (4.0, 7.0)),
    "storage": Template(
        (("shelves", 2, 4), ("cabinet", 1, 2), ("bookshelf", 0, 1)),
        (("door", 0.6), ("window", 0.3)),
        (8, 16), ("box", "bag", "basket", "garbage bin"), (2.6, 4.5), ("shelves", "wardrobe", "cabinet"), (0.6, 0.9)),
    "playroom": Template(
        (("table", 1, 1), ("chair", 1, 3), ("bookshelf", 0, 1), ("cabinet", 0, 2), ("sofa", 0, 1)),
        _COMMON_WALL + (("picture", 0.6), ("television", 0.4)),
        (7, 16), ("toy", "box", "basket", "bag"), (3.0, 5.5)),
}

#: which template furnishes each NYU V2 scene type
TEMPLATE_OF: dict[str, str] = {
    "basement": "living_room", "bathroom": "bathroom", "bedroom": "bedroom", "bookstore": "bookstore",
    "cafe": "dining_room", "classroom": "classroom", "computer_lab": "office", "conference_room": "office",
    "dinette": "dining_room", "dining_room": "dining_room", "exercise_room": "living_room",
    "foyer": "living_room", "furniture_store": "living_room", "home_office": "home_office",
    "home_storage": "storage", "indoor_balcony": "living_room", "kitchen": "kitchen",
    "laundry_room": "bathroom", "living_room": "living_room", "office": "office", "office_kitchen": "kitchen",
    "playroom": "playroom", "printer_room": "office", "reception_room": "living_room",
    "student_lounge": "living_room", "study": "study", "study_room": "study",
}

#: every scene type the generator builds (NYU V2 names, Table 3.2 order)
SCENE_TYPE_NAMES: tuple[str, ...] = tuple(name for name, _, _ in NYU_V2_SCENES)


def labelled_frames_per_scene(scene_type: str) -> int:
    """Labelled frames of a scene of this type as in Table 3.2: its frames per scene, rounded, in 1..3
    (bathrooms 121 / 57 -> 2, bedrooms 383 / 134 -> 3; at most 3 per room as in NYU V2). Types not
    in the table (a template's own name) get 3.

    >>> labelled_frames_per_scene("bathroom"), labelled_frames_per_scene("kitchen")
    (2, 3)
    """
    for name, scenes, frames in NYU_V2_SCENES:
        if name == scene_type:
            return int(min(3, max(1, round(frames / scenes))))
    return 3


def template(scene_type: str) -> Template:
    """The furnishing template of a scene type (an NYU V2 name or a template's own name)."""
    return TEMPLATES[TEMPLATE_OF.get(scene_type, scene_type)]


def scene_type_counts(n: int) -> dict[str, int]:
    """Scenes of each type for ``n`` scenes: largest-remainder apportionment of Table 3.2's scene counts.

    >>> sum(scene_type_counts(464).values()), scene_type_counts(464)["bedroom"]
    (464, 134)
    >>> scene_type_counts(12)["bedroom"]
    4
    """
    total = sum(s for _, s, _ in NYU_V2_SCENES)
    quota = np.array([n * s / total for _, s, _ in NYU_V2_SCENES])
    counts = np.floor(quota).astype(int)
    order = sorted(range(len(quota)), key=lambda i: (-(quota[i] - counts[i]), -NYU_V2_SCENES[i][1], i))
    for i in order[: n - int(counts.sum())]:
        counts[i] += 1
    return {name: int(c) for (name, _, _), c in zip(NYU_V2_SCENES, counts) if c}


def scene_types_for(n: int, seed: int) -> list[str]:
    """The types of ``n`` scenes: :func:`scene_type_counts` in an order shuffled by ``seed``,
    interleaved so that any prefix of the list is close to the table's proportions."""
    counts = scene_type_counts(n)
    # stride scheduling: the type furthest behind its share goes next (ties broken by the seeded order)
    rng = np.random.default_rng(seed)
    names = list(counts)
    tie = {name: float(v) for name, v in zip(names, rng.permutation(len(names)))}
    done = {name: 0 for name in names}
    out = []
    for _ in range(n):
        name = min((t for t in names if done[t] < counts[t]),
                   key=lambda t: ((done[t] + 0.5) / counts[t], tie[t]))
        done[name] += 1
        out.append(name)
    return out
