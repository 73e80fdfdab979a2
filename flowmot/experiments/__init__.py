"""User-facing studies built from the sub-commands: the demo, the robustness sweep, results."""
