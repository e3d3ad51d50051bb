"""The ATLAS operators, one folder each; they share only messages (``operators.msgs``) and
the small common modules under ``operators.common``."""
