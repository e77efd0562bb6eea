"""The AR head-mounted display agent (the headset the supervisor wears)."""
