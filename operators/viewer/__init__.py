"""Rerun visualisation of a mission: live (``operators.viewer.operator:Viewer``) or offline from
an MCAP recording (``operators.viewer.convert.convert_mcap``, ``atlas-flow view``)."""
