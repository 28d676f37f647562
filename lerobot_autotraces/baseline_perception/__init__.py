"""World-pretrained perception for LeRobot's own policies (ACT, Diffusion), so baselines can start from
pretrained perception as the AutoTraces policy does."""
