"""Static assets (CSS, JS) of the leaderboard pages; a package so that wheels include them."""
