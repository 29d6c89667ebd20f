"""Headless export of structures and runs: meshes (trimesh), tables (CSV/JSON), video (OpenCV), replay
pages (viser's scene serializer) and MuJoCo models (MJCF). Nothing here needs a browser or a display."""
