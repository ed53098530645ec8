"""The fixed split of the CC0 clips (uavtune.train.splits): by blocks of consecutive clips."""

from __future__ import annotations

import pytest

from uavtune.train import splits


def names(cls: str, numbers) -> list[str]:
    return [f"V_{cls}_{n:03d}" for n in numbers]


ALL = (
    names("DRONE", [n for n in range(1, 115) if n % 10 != 3])
    + names("BIRD", range(1, 47))
    + names("AIRPLANE", range(4, 24))
    + names("HELICOPTER", range(4, 24))
)


def test_every_clip_in_exactly_one_split_and_every_class_in_each():
    s = splits.split_of(ALL)
    assert set(s) == set(ALL)
    assert set(s.values()) == set(splits.SPLITS)
    for cls in splits.CLASSES:
        clips = [n for n in ALL if splits.video_class(n) == cls]
        held = {k: sum(s[n] == k for n in clips) for k in splits.SPLITS}
        assert held["test"] >= 0.2 * len(clips) and held["val"] >= 0.2 * len(clips), (cls, held)
        assert held["train"] >= 0.4 * len(clips), (cls, held)


def test_the_split_is_deterministic_and_ignores_the_order_given():
    assert splits.split_of(ALL) == splits.split_of(list(reversed(ALL)))


def test_consecutive_clips_stay_together():
    # blocks of five consecutive clips of a class (numbers the data set lacks are skipped)
    s = splits.split_of(ALL)
    for cls in splits.CLASSES:
        clips = sorted((n for n in ALL if splits.video_class(n) == cls), key=lambda n: int(n[-3:]))
        for i in range(0, len(clips), splits.BLOCK):
            assert len({s[n] for n in clips[i : i + splits.BLOCK]}) == 1


def test_a_name_outside_the_data_sets_scheme_is_refused():
    with pytest.raises(ValueError, match="V_<DRONE"):
        splits.split_of(["V_DRONE_001", "clip7"])


def test_the_public_folder_split(public_data):
    folder = public_data("drones/svanstrom/videos").parent
    got = {k: splits.videos(k, data_dir=folder) for k in splits.SPLITS}
    flat = [n for v in got.values() for n in v]
    assert len(flat) == len(set(flat)) == len(splits.clips(folder))
    for k, v in got.items():
        assert {splits.video_class(n) for n in v} == set(splits.CLASSES), k
