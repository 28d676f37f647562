"""Chain-of-thought rationales: meta-actions from trajectory curvature, prompts and VLM backends."""
