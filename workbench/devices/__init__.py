"""Sources of commands: keyboard, 3D mouse, scripted experts and trained policies."""
