"""checkpoint_manifest: written files verify; damage is named with the fallback."""

import json

import pytest

from rllib_mappg.checkpoint_manifest import (
    MANIFEST_FILE,
    CheckpointDamagedError,
    is_intact,
    manifest_iteration,
    verify_checkpoint,
    write_manifest,
)


def make(root, iteration, weights=b"0123456789"):
    (root / "sub").mkdir(parents=True)
    (root / "a.pkl").write_bytes(b"abc")
    (root / "sub" / "w.pkl").write_bytes(weights)
    write_manifest(root, training_iteration=iteration)
    return root


def test_round_trip_and_later_files_are_ignored(tmp_path):
    ck = make(tmp_path / "checkpoint_000000", 3)
    manifest = json.loads((ck / MANIFEST_FILE).read_text())
    assert set(manifest["files"]) == {"a.pkl", "sub/w.pkl"} and manifest["training_iteration"] == 3
    (ck / ".metadata.json").write_text("{}")  # Tune's, written after the save
    assert verify_checkpoint(ck)["training_iteration"] == 3
    assert verify_checkpoint(ck / "sub") is not None  # a component inside it
    assert is_intact(ck) and manifest_iteration(ck) == 3


def test_no_manifest_is_unverified_not_damaged(tmp_path):
    (tmp_path / "x").mkdir()
    assert verify_checkpoint(tmp_path / "x") is None and not is_intact(tmp_path / "x")


@pytest.mark.parametrize("damage,problem", [
    (lambda p: p.write_bytes(b"01234"), "has 5 bytes, 10 were written (truncated?)"),
    (lambda p: p.write_bytes(b"0123456788"), "differs from what was written"),
    (lambda p: p.unlink(), "is missing"),
])
def test_damage_names_the_file_and_the_newest_intact_sibling(tmp_path, damage, problem):
    make(tmp_path / "checkpoint_000000", 3)
    make(tmp_path / "checkpoint_000001", 6)
    damaged_older = make(tmp_path / "checkpoint_000002", 9)
    ck = make(tmp_path / "checkpoint_000003", 12)
    (damaged_older / "a.pkl").write_bytes(b"xyz")
    damage(ck / "sub" / "w.pkl")
    with pytest.raises(CheckpointDamagedError) as info:
        verify_checkpoint(ck)
    e = info.value
    assert e.file == "sub/w.pkl" and problem in str(e)
    assert e.fallback == tmp_path / "checkpoint_000001" and e.fallback_iteration == 6
    assert str(e).endswith(f"beside it is {tmp_path / 'checkpoint_000001'} (after iteration 6).")
    # A component elsewhere in the checkpoint is still readable on its own.
    with pytest.raises(CheckpointDamagedError):
        verify_checkpoint(ck / "sub")


def test_unreadable_manifest_is_damage(tmp_path):
    ck = make(tmp_path / "checkpoint_000000", 1)
    (ck / MANIFEST_FILE).write_text("{trunc")
    with pytest.raises(CheckpointDamagedError, match=f"{MANIFEST_FILE} is not readable. No intact"):
        verify_checkpoint(ck)


def test_resume_takes_a_newer_complete_checkpoint_only_if_its_iterations_are_logged(tmp_path):
    from rllib_mappg.checkpoint_manifest import choose_restore_checkpoint

    registered = make(tmp_path / "checkpoint_000000", 3)
    newer = make(tmp_path / "checkpoint_000001", 6)
    # Written after Tune last saved its state, and logged: restore from it.
    chosen, it, note = choose_restore_checkpoint(tmp_path, registered, 3, last_logged=7)
    assert (chosen, it) == (newer, 6) and "written after checkpoint_000000" in note
    # Its iterations are not in result.json: keep the registered one, re-run them.
    assert choose_restore_checkpoint(tmp_path, registered, 3, last_logged=5)[:2] == (registered, 3)
    # No registered checkpoint: Tune starts over.
    assert choose_restore_checkpoint(tmp_path, None, 0, last_logged=7)[:2] == (None, 0)
    # The registered one damaged, and the newer one not logged: nothing to fall back to.
    (registered / "a.pkl").write_bytes(b"ab")
    with pytest.raises(CheckpointDamagedError, match="No intact checkpoint"):
        choose_restore_checkpoint(tmp_path, registered, 3, last_logged=5)
    chosen, it, note = choose_restore_checkpoint(tmp_path, registered, 3, last_logged=6)
    assert (chosen, it) == (newer, 6) and "checkpoint_000000 is damaged (a.pkl)" in note


def test_unreadable_manifests_side_by_side_are_each_damage(tmp_path):
    # Each one's fallback search reads the other's manifest: no loop between them.
    first = make(tmp_path / "checkpoint_000000", 1)
    second = make(tmp_path / "checkpoint_000001", 2)
    for ck in (first, second):
        (ck / MANIFEST_FILE).write_text("{trunc")
    with pytest.raises(CheckpointDamagedError, match="is not readable. No intact") as info:
        verify_checkpoint(second)
    assert info.value.fallback is None and not is_intact(first)


def _rewrite(ck, **changes):
    manifest = json.loads((ck / MANIFEST_FILE).read_text())
    for key, value in changes.items():
        if value is None:
            manifest.pop(key, None)
        else:
            manifest[key] = value
    (ck / MANIFEST_FILE).write_text(json.dumps(manifest))


def test_manifest_records_its_format_and_the_package_version(tmp_path):
    import rllib_mappg
    from rllib_mappg.checkpoint_manifest import MANIFEST_FORMAT

    manifest = json.loads((make(tmp_path / "checkpoint_000000", 1) / MANIFEST_FILE).read_text())
    assert manifest["format"] == MANIFEST_FORMAT
    assert manifest["rllib_mappg_version"] == rllib_mappg.__version__


def test_a_manifest_of_an_earlier_version_without_format_or_version_still_verifies(tmp_path):
    ck = make(tmp_path / "checkpoint_000000", 4)
    _rewrite(ck, format=None, rllib_mappg_version=None)
    assert verify_checkpoint(ck)["training_iteration"] == 4 and is_intact(ck)


def test_a_newer_manifest_format_is_refused_with_the_upgrade_to_make(tmp_path):
    from rllib_mappg.checkpoint_manifest import (
        MANIFEST_FORMAT,
        CheckpointFormatError,
        choose_restore_checkpoint,
    )

    older = make(tmp_path / "checkpoint_000000", 3)
    newer = make(tmp_path / "checkpoint_000001", 6)
    _rewrite(newer, format=MANIFEST_FORMAT + 1, rllib_mappg_version="9.0.0")
    message = (f"Checkpoint {newer} was written by rllib-mappg 9.0.0 (manifest format "
               f"{MANIFEST_FORMAT + 1}); this rllib-mappg")
    with pytest.raises(CheckpointFormatError, match="Upgrade rllib-mappg") as info:
        verify_checkpoint(newer / "sub")
    assert str(info.value).startswith(message) and info.value.written_by == "9.0.0"
    # Not a fallback either: its files cannot be checked.
    assert not is_intact(newer)
    (older / "a.pkl").write_bytes(b"xyz")
    with pytest.raises(CheckpointDamagedError, match="No intact checkpoint lies beside it"):
        verify_checkpoint(older)
    # A resume registered on it is refused, not moved to an older checkpoint.
    (older / "a.pkl").write_bytes(b"abc")
    with pytest.raises(CheckpointFormatError, match="Upgrade rllib-mappg"):
        choose_restore_checkpoint(tmp_path, newer, 6, last_logged=6)
    _rewrite(newer, rllib_mappg_version=None)
    with pytest.raises(CheckpointFormatError, match="written by a newer rllib-mappg"):
        verify_checkpoint(newer)


@pytest.mark.parametrize("bad_format", ["2", 0, True, 1.5])
def test_a_manifest_format_that_is_no_version_number_is_unreadable(tmp_path, bad_format):
    ck = make(tmp_path / "checkpoint_000000", 1)
    _rewrite(ck, format=bad_format)
    with pytest.raises(CheckpointDamagedError, match=f"{MANIFEST_FILE} is not readable"):
        verify_checkpoint(ck)
    assert not is_intact(ck)


def test_a_manifest_listing_no_files_is_not_intact(tmp_path):
    from rllib_mappg.checkpoint_manifest import choose_restore_checkpoint

    intact = make(tmp_path / "checkpoint_000000", 2)
    emptied = make(tmp_path / "checkpoint_000001", 4)
    _rewrite(emptied, files={})
    assert not is_intact(emptied)
    with pytest.raises(CheckpointDamagedError, match=f"{MANIFEST_FILE} lists no files") as info:
        verify_checkpoint(emptied)
    assert info.value.fallback == intact
    chosen, it, note = choose_restore_checkpoint(tmp_path, emptied, 4, last_logged=4)
    assert (chosen, it) == (intact, 2) and "is damaged" in note
