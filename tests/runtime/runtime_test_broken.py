"""A module that fails at import time (the checker must report it, not crash)."""
raise RuntimeError("this module is broken on purpose")
