"""Support for the tests that run Godot's Web export: its pages, its node scripts, a PCK writer and
the project the tests pack for it."""
