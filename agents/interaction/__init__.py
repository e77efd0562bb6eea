"""What every agent that asks a supervisor shares: the profile of the supervisor's
answers that it learns from (`profile`). Core layer: imports nothing of ours."""
