"""Scenes: domain specs, sampling, SceneConfig, procedural assets, SAPIEN rendering."""
