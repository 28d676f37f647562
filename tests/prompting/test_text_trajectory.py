import torch

from lerobot_autotraces.prompting.text_trajectory import format_trajectory, parse_trajectory


def test_round_trip_with_fixed_decimals():
    points = torch.tensor([[1.234, -0.5], [2.0, 0.125]])
    text = format_trajectory(points, 2)
    assert text == "[(1.23, -0.50), (2.00, 0.12)]" or text == "[(1.23, -0.50), (2.00, 0.13)]"
    parsed, ok = parse_trajectory(text, 2)
    assert ok
    assert torch.allclose(parsed, points, atol=0.01)


def test_wrong_count_is_an_execution_failure():
    parsed, ok = parse_trajectory("[(1.00, 0.00), (2.00, 0.00)]", 3)
    assert not ok
    assert parsed.tolist() == [[1.0, 0.0], [2.0, 0.0], [2.0, 0.0]]


def test_malformed_output_never_raises():
    for text in ["", "garbage", "[(1.0, 2.0", "(1.0, x)", "[(1.0, 2.0)] trailing", "[[[", "[(1e9, -)]"]:
        parsed, ok = parse_trajectory(text, 2)
        assert not ok
        assert parsed.shape == (2, 2)
