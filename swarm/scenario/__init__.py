"""What a run flies: the scenario file, its faults, missions and overrides."""
