"""Annotations: LabelMe import, name normalisation, class vocabularies and mappings, support.

Modules (one responsibility each):

- :mod:`nyud.annotations.io`       annotation folders (vocabulary + one ``.npz`` per frame)
- :mod:`nyud.annotations.vocab`    NYU V2's 894 names and the 40/13/4/20/V1 class mappings
- :mod:`nyud.annotations.names`    name normalisation (synonyms, plurals, instance suffixes)
- :mod:`nyud.annotations.labelme`  MIT LabelMe XML / labelme JSON parsing and rasterisation
- :mod:`nyud.annotations.importer` ``nyud labelme import``: folders, instances, report, support files
- :mod:`nyud.annotations.support`  support relations: NYU ``support_labels.mat`` form, validation
- :mod:`nyud.annotations.drawing`  support relations drawn over an image

See docs/annotations.md.
"""
