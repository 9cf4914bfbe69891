"""``dgmem eval``: scoring a run's navigator on episode sets, the leg-following probe and the
failure plots (top floor: it opens runs, houses and plots)."""
