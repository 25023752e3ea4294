"""An FP2 task plugin: ``press_table`` (press a table whose height the cameras see only to a few mm).

Importing this package imports nothing heavy; :mod:`.task` (MuJoCo, gymnasium) is imported when the task
is built through its registered factory.
"""
