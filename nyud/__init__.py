"""nyud: build NYU-Depth-style RGB-D indoor scene datasets and benchmark methods on them.

Layout (one folder per part of the mission):

- ``nyud``            dataset tooling and the ``nyud`` command line (this package)
- ``nyud.metrics``    the benchmark's metrics and submission scoring (folder ``metrics/``)
- ``nyud.baselines``  reference implementations of the thesis's methods (folder ``baselines/``)
- ``nyud.leaderboard`` results store, tables, plots and the static page (folder ``leaderboard/``)

The core records every part shares are in :mod:`nyud.records` and :mod:`nyud.camera`; the
exception types in :mod:`nyud.errors`.
"""

__version__ = "0.1.0"
