"""Gymnasium environments on the cvip_sim plant (registered on import)."""
