"""The paper's kinematic analysis: Monte-Carlo workspaces, volumes, SLI, voids, and reports."""
