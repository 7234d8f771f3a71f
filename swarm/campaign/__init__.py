"""Campaigns: one scenario flown over many seeds and conditions."""
