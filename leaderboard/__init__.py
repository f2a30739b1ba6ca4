"""nyud.leaderboard: results store, regenerated benchmark tables and plots, static page."""
