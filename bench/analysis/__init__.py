"""Stage 2, analysis: load a spec's records (aggregate), statistics, claims and the leaderboard."""
