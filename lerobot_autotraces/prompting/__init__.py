"""How a sample becomes a prompt and an answer becomes waypoints: the prompt builder, its settings, the
backbone's chat format, the trajectory modes (`point`, `text`, `fixed`), coordinates as text, rationales, and
the batch keys the prompt step writes."""
