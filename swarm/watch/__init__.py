"""The live view: its server, what feeds it, what it draws, the page."""
