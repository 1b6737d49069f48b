"""coopmanip_env: the plant (see README)."""
