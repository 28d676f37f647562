import pytest

from lerobot_autotraces.utils.jsonl_log import JsonlLogError, open_for_append


def test_appends_create_the_file_and_keep_what_it_holds(tmp_path):
    path = tmp_path / "log.jsonl"
    with open_for_append(path) as log:
        log.write("one\n")
    with open_for_append(path) as log:
        log.write("two\n")
    assert path.read_text() == "one\ntwo\n"


@pytest.mark.parametrize("target_exists", [True, False])
def test_a_link_is_refused_and_its_target_is_left_as_it_was(tmp_path, target_exists):
    target = tmp_path / "elsewhere.txt"
    if target_exists:
        target.write_text("theirs\n")
    link = tmp_path / "log.jsonl"
    link.symlink_to(target)
    with pytest.raises(JsonlLogError, match=r"log.jsonl is a symbolic link \(to .*elsewhere.txt\)"):
        open_for_append(link)
    assert (target.read_text() == "theirs\n") if target_exists else not target.exists()
