"""Checkpoints as untrusted input (no remote code, named errors) and the model card pushed with them."""
