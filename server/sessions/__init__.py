"""Recorded sessions: the file format (`format`), the recorder, playback (its
state at a playhead, its 3D view), `replay --verify`, the exports and the
`replay` / `export` commands. No FastAPI."""
