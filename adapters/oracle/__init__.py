"""The privileged ``oracle`` backend: the camera-only plan of a sim world as chunks (diagnostics only)."""
