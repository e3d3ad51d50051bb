"""A recorder restarted after SIGKILL keeps the killed file and continues in the next one."""
import shutil
from pathlib import Path

from atlas_flow.cli_record import _unfinished_mcap, continuation_path

DATA = Path(__file__).resolve().parents[1] / "data"


def test_a_killed_recording_is_continued_in_the_next_file_not_overwritten(tmp_path):
    killed = tmp_path / "mission.mcap"
    shutil.copyfile(DATA / "record_killed.mcap", killed)
    assert _unfinished_mcap(str(killed))
    assert continuation_path(str(killed)) == str(tmp_path / "mission.1.mcap")
    (tmp_path / "mission.1.mcap").write_bytes(b"x")
    assert continuation_path(str(killed)) == str(tmp_path / "mission.2.mcap")
    finished = tmp_path / "done.mcap"
    shutil.copyfile(DATA / "record_chain.mcap", finished)
    assert not _unfinished_mcap(str(finished))            # a complete file is re-recorded as before
    assert not _unfinished_mcap(str(tmp_path / "absent.mcap"))
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert not _unfinished_mcap(str(tmp_path / "empty.mcap"))
