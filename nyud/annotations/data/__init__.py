"""Package data of :mod:`nyud.annotations`: the class tables (``*.tsv``) and their generator.

The tables are generated once by ``make_tables.py`` from the real NYU mapping files and
committed; :mod:`nyud.annotations.vocab` reads them at import time.
"""
