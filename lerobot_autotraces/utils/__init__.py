"""Small shared pieces: resumable JSONL logs and atomic JSON writes, setting ranges, finite-input checks."""
