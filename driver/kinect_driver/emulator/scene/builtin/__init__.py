"""The built-in scene files (package data): empty_room, walk, crossing, chase (docs/scenes.md)."""
