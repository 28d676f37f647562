"""Write a tiny AutoTraces checkpoint in the layout of commit 65ce48f and what it answers.

Its weights sit at the policy's top level (`vlm.*`, `point_encoder.*`, ...);
tests/checkpoints/test_checkpoint_layouts.py loads it with the current layout. It was written, on a
checkout of 65ce48f, by
`HF_HUB_OFFLINE=1 PYTHONPATH=. python tests/data/checkpoint_65ce48f/make_fixture.py OUT/checkpoint`
(OUT/expected.json beside it: the waypoints and the eval-mode per-sample losses on the sample dataset).
"""

import json
import sys
from pathlib import Path

import torch

from lerobot_autotraces.world.sample_data import SampleDataConfig, write_sample_dataset
from tests.fixtures import build, inference_batch, raw_batch

out = Path(sys.argv[1])
root = out.parent / "sample"
write_sample_dataset(SampleDataConfig(output_dir=root, episodes=3, frames=24, use_videos=False))
torch.manual_seed(0)
policy, pre, post, dataset = build(str(root))
generator = torch.Generator().manual_seed(1)
with torch.no_grad():
    for name, param in policy.named_parameters():
        if param.requires_grad or name.startswith(("point_", "point_query")):
            param.add_(0.05 * torch.randn(param.shape, generator=generator))
policy.save_pretrained(out)
pre.save_pretrained(out)
post.save_pretrained(out)
indices, horizons = [0, 10, 40], [4, 3, 4]
policy.eval()
prediction = policy.predict_trajectory(pre(inference_batch(dataset, indices, horizons)))
with torch.no_grad():
    torch.manual_seed(2)  # the preprocessor draws each training sample's horizon
    losses, _ = policy(pre(raw_batch(dataset, indices)), reduction="none")
expected = {
    "indices": indices,
    "horizons": horizons,
    "waypoints": prediction.waypoints.tolist(),
    "per_sample_loss": losses.tolist(),
}
(out.parent / "expected.json").write_text(json.dumps(expected, indent=1))
