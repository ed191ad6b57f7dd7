"""The leaderboard as a package: its studies (robustness, ablation) beside the scoring and rendering."""
