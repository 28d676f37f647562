"""The AutoTraces network and its parts: `AutoTracesNetwork` (network.py), the point modules and what they
read, `<point>` tokens, the KV-cached generation loop, frame features, training perturbations, inference
speed-ups and optimizer presets. `AutoTracesPolicy` (modeling_autotraces.py) wraps it for LeRobot."""
