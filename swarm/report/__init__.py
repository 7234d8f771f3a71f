"""What a run leaves: its logs read back, metrics, figures, exports."""
