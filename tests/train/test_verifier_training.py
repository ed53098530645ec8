"""The patch verifier's training code (uavtune.train.verifier): labels, groups, and an export that
the app's loader reads and that computes what the trained network computes. The torch parts are
skipped without torch (it is only in the 'train' extra)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from uavtune.pipelines.neighbours.verifier import Verifier
from uavtune.train import verifier as V


def test_boxes_are_labelled_uav_only_with_their_centre_on_a_truth_box():
    truth = np.array([[100.0, 100.0, 120.0, 110.0]])
    boxes = np.array(
        [
            [102.0, 101.0, 118.0, 109.0],  # on it
            [103.0, 100.0, 121.0, 111.0],  # on it too, but farther from its centre: one box per truth box
            [300.0, 300.0, 320.0, 310.0],  # elsewhere
        ]
    )
    assert V.label_boxes(boxes, truth).tolist() == [1, 0, 0]
    assert V.label_boxes(boxes, np.zeros((0, 4))).tolist() == [0, 0, 0]


def test_groups_split_uavs_and_the_places_false_boxes_come_from():
    y_real = np.array([1, 0, 0, 0, 0, 1])
    cls = np.array(["drone", "drone", "bird", "airplane", "helicopter", "drone"])
    y_gen = np.array([0, 1])
    g = V.groups_of(y_real, cls, y_gen)
    assert g["uav_real"].tolist() == [0, 5] and g["uav_generated"].tolist() == [7]
    assert g["clutter_drone_clips"].tolist() == [1] and g["bird_clips"].tolist() == [2]
    assert g["airplane_clips"].tolist() == [3] and g["helicopter_clips"].tolist() == [4]
    assert g["clutter_generated"].tolist() == [6]
    assert "uav_far" not in g  # no far views
    extra = ("aircraft_generated", "uav_pasted", "uav_far")  # the options' groups
    assert sum(v for k, v in V.GROUPS.items() if k not in extra) == pytest.approx(1.0)
    g = V.groups_of(y_real, cls, y_gen, n_aircraft=2, n_quad=3)  # [real 6, generated 2, aircraft 2, quadcopters 3]
    assert g["aircraft_generated"].tolist() == [8, 9] and g["uav_pasted"].tolist() == [10, 11, 12]
    uav = sum(V.GROUPS[k] for k in ("uav_real", "uav_generated", "uav_pasted"))
    both = sum(v for k, v in V.GROUPS.items() if k != "uav_far")
    assert uav == pytest.approx(both / 2)  # with both generated sets, half of a batch are UAVs
    far = np.array([False, False, True, False, False, True])  # patches 2 and 5 from far views
    g = V.groups_of(y_real, cls, y_gen, far=far)
    assert g["uav_real"].tolist() == [0] and g["uav_far"].tolist() == [5]  # a far drone has its own group
    assert g["bird_clips"].tolist() == [2]  # a far bird stays with its clip's class


def _toy_set(n=96):
    """Bright discs (UAV) against flat noise (not): STORE-px patches at every scale."""
    rng = np.random.default_rng(0)
    p = rng.normal(120, 6, (n, 3 * len(V.CONTEXTS), V.STORE, V.STORE))
    y = np.arange(n) % 2
    yy, xx = np.mgrid[0 : V.STORE, 0 : V.STORE] - (V.STORE - 1) / 2
    p[y == 1] += 80 * (np.hypot(yy, xx) < 5)
    return np.clip(p, 0, 255).astype(np.uint8), y


def _torch_toy():
    """torch (deterministic, one thread; the test skips without torch or onnx), the toy set and its
    two groups."""
    torch = pytest.importorskip("torch", reason="torch is only in the 'train' extra")
    pytest.importorskip("onnx", reason="the export writes metadata with the onnx package")
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(1)
    patches, y = _toy_set()
    return torch, patches, y, {"uav_real": np.flatnonzero(y == 1), "clutter_drone_clips": np.flatnonzero(y == 0)}


def test_training_is_deterministic_and_the_export_computes_the_network(tmp_path):
    torch, patches, y, groups = _torch_toy()
    digests = []
    for k in range(2):
        torch.manual_seed(0)
        net = V.train(torch, patches, y, groups, steps=40, batch=32, lr=3e-3, seed=0, log=lambda _m: None)
        out = tmp_path / f"v{k}.onnx"
        V.export(torch, net, out, "test")
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    ver = Verifier(tmp_path / "v0.onnx", threads=1)
    assert (ver.patch, ver.contexts, ver.min_side_px) == (V.PATCH, V.CONTEXTS, V.MIN_SIDE)
    assert ver.note == "test"  # the training command the export records
    # the ONNX graph (normalisation inside) against the torch network on the same centre views
    want = V.predict(torch, net, patches)
    views = V.centre_view(torch, torch.from_numpy(patches).float()).numpy()
    got = ver.score_patches(views)
    assert np.abs(got - want).max() < 1e-4
    # and it has learnt the toy task
    assert (got[y == 1] > 0.5).mean() > 0.9 and (got[y == 0] < 0.5).mean() > 0.9


def test_an_ensemble_exports_the_mean_of_its_members_and_its_first_member_is_the_single_network(tmp_path):
    torch, patches, y, groups = _torch_toy()

    def fit(member):
        return V.train(
            torch, patches, y, groups, steps=20, batch=32, lr=3e-3, seed=0, member=member, log=lambda _m: None
        )

    torch.manual_seed(0)
    single = fit(0)
    torch.manual_seed(0)
    nets = [fit(0), fit(1)]
    p_single, p0, p1 = (V.predict(torch, n, patches) for n in (single, nets[0], nets[1]))
    assert np.array_equal(p_single, p0)  # member 0 is the network the seed alone gives
    assert np.abs(p0 - p1).max() > 1e-3  # member 1 is another network
    V.export(torch, nets, tmp_path / "e.onnx", "test")
    views = V.centre_view(torch, torch.from_numpy(patches).float()).numpy()
    got = Verifier(tmp_path / "e.onnx", threads=1).score_patches(views)
    assert np.abs(got - (p0 + p1) / 2).max() < 1e-4


def test_a_verifier_at_two_scales_loads_with_its_scales_and_a_wrong_count_is_refused(tmp_path):
    torch, _, y, groups = _torch_toy()
    onnx = pytest.importorskip("onnx")
    from uavtune.pipelines.base import InputError

    ctx = (1.25, 3.0)
    patches = np.concatenate([_toy_set()[0]] * 2, axis=1)  # the same toy picture at both scales
    net = V.train(torch, patches, y, groups, steps=5, batch=16, lr=3e-3, seed=0, contexts=ctx, log=lambda _m: None)
    V.export(torch, net, tmp_path / "two.onnx", "test", ctx)
    ver = Verifier(tmp_path / "two.onnx", threads=1)
    assert ver.contexts == ctx
    img = np.full((120, 160, 3), 90, np.uint8)
    assert ver.patches(img, np.array([[70.0, 50.0, 80.0, 60.0]])).shape == (1, 6, V.PATCH, V.PATCH)
    assert 0.0 <= ver.score(img, np.array([[70.0, 50.0, 80.0, 60.0]]))[0] <= 1.0
    m = onnx.load(str(tmp_path / "two.onnx"))  # the metadata names one scale, the graph takes two
    for prop in m.metadata_props:
        if prop.key == "uavtune_verifier":
            prop.value = prop.value.replace("[1.25, 3.0]", "[1.25]")
    onnx.save(m, str(tmp_path / "bad.onnx"))
    with pytest.raises(InputError) as e:
        Verifier(tmp_path / "bad.onnx")
    assert "bad.onnx" in str(e.value) and "channels" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "args, said",
    [
        (["--aircraft-px", "6"], "'6': expected the smallest and the largest size in px"),
        (["--drones-px", "30,6"], "'30,6': expected the smallest and the largest size in px"),
        (["--contexts", "1.25,wide"], "'1.25,wide': expected positive numbers separated by commas"),
        (["--photometric", "blur"], "--photometric: invalid choice: 'blur'"),
    ],
)
def test_a_bad_size_or_scale_option_is_refused_in_one_line(args, said, capsys):
    with pytest.raises(SystemExit) as e:
        V.main(["--out", "unused.onnx", *args])
    err = capsys.readouterr().err
    assert e.value.code == 2 and said in err.splitlines()[-1] and "Traceback" not in err


def test_camera_noise_casts_blurs_and_noises_within_its_bounds_and_gain_mode_adds_none():
    torch = pytest.importorskip("torch")
    g = torch.Generator().manual_seed(3)
    flat = torch.full((400, 3, 40, 40), 128.0)
    out = V.augment(torch, flat, g, photometric="gain")
    # gain and gamma only: a flat patch stays flat and grey (the same factor on every channel)
    assert float(out.std(dim=(2, 3)).max()) < 1e-3
    assert float((out[:, 0] - out[:, 2]).abs().max()) < 1e-3
    x = V.camera_noise(torch, flat, torch.Generator().manual_seed(3))
    means = x.mean(dim=(2, 3))
    ratio = means / 128.0
    # each channel's cast within +-CAST in log (noise averages out over 1600 px), and not all alike
    assert float(ratio.log().abs().max()) < V.CAST + 0.01
    assert float((ratio[:, 0] - ratio[:, 2]).abs().mean()) > 0.03
    # noise: the spread of a patch is drawn from 0 to NOISE grey levels (a [1 2 1] blur on some lowers it)
    spread = x.std(dim=(2, 3)).mean(dim=1)
    assert float(spread.max()) < V.NOISE * 1.1 and float(spread.median()) > 0.5
    assert bool((x >= 0).all() and (x <= 255).all())


def test_camera_noise_blurs_its_share_of_the_patches(monkeypatch):
    torch = pytest.importorskip("torch")
    # a 1-px checkerboard, no cast and no noise: the [1 2 1] blur flattens it to its mean, so the
    # patches it touched are the ones whose contrast fell, about BLUR_SHARE of them
    board = (torch.arange(40)[:, None] + torch.arange(40)[None, :]) % 2 * 100.0 + 50.0
    x = board.expand(2000, 3, 40, 40).clone()
    monkeypatch.setattr(V, "CAST", 0.0)
    monkeypatch.setattr(V, "NOISE", 0.0)
    out = V.camera_noise(torch, x, torch.Generator().manual_seed(5))
    inner = out[:, :, 1:-1, 1:-1].std(dim=(1, 2, 3))
    blurred = inner < 1.0
    assert float(inner[~blurred].min()) > 49.0  # the others untouched
    assert abs(float(blurred.float().mean()) - V.BLUR_SHARE) < 0.04
    with pytest.raises(ValueError, match="photometric 'blur'"):
        V.augment(torch, x[:2], torch.Generator().manual_seed(0), photometric="blur")


def test_training_clips_add_the_validation_split_and_never_a_test_clip(tmp_path):
    from uavtune.train import splits

    (tmp_path / "videos").mkdir()
    (tmp_path / "labels").mkdir()
    names = [f"V_DRONE_{n:03d}" for n in range(1, 61)] + [f"V_BIRD_{n:03d}" for n in range(1, 31)]
    names += [f"V_AIRPLANE_{n:03d}" for n in range(1, 16)] + [f"V_HELICOPTER_{n:03d}" for n in range(1, 16)]
    for n in names:
        (tmp_path / "videos" / f"{n}.mp4").write_bytes(b"")
        (tmp_path / "labels" / f"{n}.csv").write_text("frame,x,y,w,h\n")
    split = splits.split_of(names)
    train = V.training_clips("train", tmp_path)
    both = V.training_clips("train+val", tmp_path)
    assert train and {split[n] for n in train} == {"train"}
    assert both[: len(train)] == train and {split[n] for n in both[len(train) :]} == {"val"}
    assert sorted(both) == sorted(n for n in names if split[n] != "test")
    with pytest.raises(ValueError, match="test split"):
        V.training_clips("train+test", tmp_path)
