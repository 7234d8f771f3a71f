"""Flying a scenario: the lockstep and distributed runners and what they drive."""
