"""The suite's steps, one module each."""
