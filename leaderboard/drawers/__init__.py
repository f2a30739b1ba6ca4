"""Built-in drawers, one module per method family (see :mod:`nyud.leaderboard.drawings`).

Every module of this package is imported by :func:`nyud.leaderboard.drawings.drawers`; a module
registers its drawers with :func:`nyud.leaderboard.drawings.register` when imported. Shared
drawing helpers live in :mod:`nyud.leaderboard.drawers.common`.
"""
