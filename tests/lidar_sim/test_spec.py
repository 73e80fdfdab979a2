import numpy as np
import pytest

from lidar_sim import PRESETS, LidarSimError, LidarSpec, get_lidar_spec


def test_presets_exist_and_hdl64e_matches_kitti():
    assert {"hdl64e", "vlp32c", "vlp16"} <= set(PRESETS)
    assert any(s.n_beams == 128 for s in PRESETS.values())
    s = get_lidar_spec("hdl64e-ideal")
    assert s.n_beams == 64 and s.azimuth_steps == 2000 and s.rotation_hz == 10.0
    assert max(s.elevations_deg) == pytest.approx(2.0)
    assert min(s.elevations_deg) == pytest.approx(-24.8)
    assert s.max_range == 120.0 and s.mount_height == 1.73 and s.returns is None
    assert s.n_rays == 128_000 and s.period == pytest.approx(0.1)
    # the KITTI-like default: the lasers as KITTI's unit fired them, 80 m, a return model
    k = get_lidar_spec("hdl64e")
    assert k.n_beams == 64 and k.azimuth_steps == 2000 and k.max_range == 80.0
    assert max(k.elevations_deg) == pytest.approx(2.60)
    assert min(k.elevations_deg) == pytest.approx(-23.61)
    steps = -np.diff(k.elevations_deg)
    assert np.all(steps > 0) and steps.max() / steps.min() > 2  # uneven, as the real unit
    assert k.returns is not None and len(k.returns.gain) == 64
    assert get_lidar_spec("VLP16").n_beams == 16
    assert get_lidar_spec("vlp32c").n_beams == 32


def test_unknown_preset_lists_presets():
    with pytest.raises(LidarSimError) as e:
        get_lidar_spec("hdl32")
    for name in PRESETS:
        assert name in str(e.value)
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(elevations_deg=()),
        dict(elevations_deg=(np.nan,)),
        dict(elevations_deg=(95.0,)),
        dict(azimuth_steps=0),
        dict(azimuth_steps=10.5),
        dict(rotation_hz=0.0),
        dict(min_range=5.0, max_range=2.0),
        dict(max_range=np.inf),
        dict(range_noise_sigma=-1.0),
        dict(dropout_prob=1.5),
        dict(dropout_prob=(0.1, 0.2)),
    ],
)
def test_bad_specs_raise(kwargs):
    base = dict(name="x", elevations_deg=(0.0, -1.0, -2.0), azimuth_steps=100)
    base.update(kwargs)
    with pytest.raises(LidarSimError):
        LidarSpec(**base)


def test_ray_directions_layout():
    s = LidarSpec("t", (10.0, 0.0, -10.0), 8)
    d = s.ray_directions()
    assert d.shape == (24, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # azimuth-major: ray i is beam i % 3 at step i // 3
    el = np.rad2deg(np.arcsin(d[:, 2]))
    assert np.allclose(el, np.tile([10.0, 0.0, -10.0], 8))
    # step azimuth_steps // 2 looks forward, step 0 backwards, clockwise from above
    assert np.allclose(d[4 * 3 + 1], [1, 0, 0])
    assert np.allclose(d[0 * 3 + 1], [-1, 0, 0])
    assert np.allclose(d[2 * 3 + 1], [0, 1, 0])  # rear -> left -> front -> right
    assert s.time_offsets()[4] == 0.0
    assert np.allclose(np.diff(s.time_offsets()), 1 / (8 * 10.0))
    assert not d.flags.writeable


def test_noiseless_copy():
    s = get_lidar_spec("hdl64e").noiseless()
    assert s.range_noise_sigma == 0 and s.dropout_prob == 0 and s.n_beams == 64
