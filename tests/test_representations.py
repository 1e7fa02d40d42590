"""Representations: torch modules, their numba fast paths, and tonic's voxel grid."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from siamevent.errors import ConfigError, EventValidationError
from siamevent.representations import (
    REPRESENTATIONS,
    EventSpikeTensor,
    FastEmbedder,
    KernelTable,
    RepresentationConfig,
    VoxelGrid,
    embed_fast,
    make_representation,
    trilinear_kernel,
)

HEIGHT, WIDTH = 12, 17


def random_events(n, seed=0, margin=2, duration=50_000, t_start=1_000_000):
    """Time-sorted events, some outside the grid by up to ``margin`` pixels."""
    rng = np.random.default_rng(seed)
    x = rng.integers(-margin, WIDTH + margin, n)
    y = rng.integers(-margin, HEIGHT + margin, n)
    t = np.sort(rng.integers(t_start, t_start + duration, n))
    p = rng.integers(0, 2, n)
    return x, y, t, p


def as_tensor(x, y, t, p):
    return torch.tensor(np.stack([x, y, t, p], axis=1), dtype=torch.float64)


def module_output(module, x, y, t, p, window=None):
    windows = None if window is None else torch.tensor([window], dtype=torch.float64)
    with torch.no_grad():
        return module([as_tensor(x, y, t, p)], HEIGHT, WIDTH, windows)[0].numpy()


def perturbed_est(seed=3):
    """An EST whose MLP has moved away from the trilinear init, as after training."""
    torch.manual_seed(seed)
    module = EventSpikeTensor(bins=5, hidden=(12, 8))
    with torch.no_grad():
        for param in module.value_layer.parameters():
            param.add_(0.2 * torch.randn_like(param))
    return module


@pytest.mark.parametrize("hidden", [(2, 1), (30, 30), (100, 100), (8, 4, 4)])
@pytest.mark.parametrize("bins", [2, 9])
def test_est_initial_kernel_is_exactly_trilinear(hidden, bins):
    module = EventSpikeTensor(bins=bins, hidden=hidden)
    offsets = torch.linspace(-1.5, 1.5, 30001)
    with torch.no_grad():
        kernel = module.kernel(offsets).numpy()
    np.testing.assert_array_equal(kernel, trilinear_kernel(offsets.numpy(), bins))


@pytest.mark.parametrize("name", REPRESENTATIONS)
def test_fast_path_equals_module_forward(name):
    x, y, t, p = random_events(3000)
    module = make_representation(name, bins=9)
    expected = module_output(module, x, y, t, p)
    assert expected.shape == (module.num_channels, HEIGHT, WIDTH)
    assert np.abs(expected).sum() > 0
    for fast in (embed_fast(name, x, y, t, p, HEIGHT, WIDTH),
                 FastEmbedder.from_module(module)(x, y, t, p, HEIGHT, WIDTH)):
        assert fast.dtype == np.float32 and fast.shape == expected.shape
        if name.startswith("count"):
            np.testing.assert_array_equal(fast, expected)
        else:
            np.testing.assert_allclose(fast, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", REPRESENTATIONS)
def test_explicit_window_drops_outside_events_in_both_paths(name):
    x, y, t, p = random_events(2000, seed=1)
    window = (float(t[300]), float(t[1500]))
    module = make_representation(name)
    expected = module_output(module, x, y, t, p, window)
    inside = (t >= window[0]) & (t <= window[1])
    np.testing.assert_allclose(
        expected, module_output(module, x[inside], y[inside], t[inside], p[inside], window), rtol=1e-5, atol=1e-6
    )
    fast = embed_fast(name, x, y, t, p, HEIGHT, WIDTH, t0=window[0], t1=window[1])
    np.testing.assert_allclose(fast, expected, rtol=1e-5, atol=1e-5)


def test_trained_kernel_fast_path_within_documented_bound():
    module = perturbed_est()
    x, y, t, p = random_events(4000, seed=2)
    expected = module_output(module, x, y, t, p)
    table = module.kernel_table(resolution=64)
    cells, samples_per_cell = 2 * 4 * 64, 50
    offsets = np.linspace(-1.0, 1.0, cells * samples_per_cell + 1)
    with torch.no_grad():
        exact = module.kernel(torch.as_tensor(offsets, dtype=torch.float64)).numpy().astype(np.float64)
    kernel_error = np.abs(table(offsets) - exact).max()
    # KernelTable's documented bound: h/4 times the slope change inside a cell
    spacing = 1.0 / (4 * 64)
    slopes = np.diff(exact) / np.diff(offsets)
    slope_change = np.abs(np.diff(slopes)).reshape(-1)
    per_cell = np.add.reduceat(slope_change, np.arange(0, len(slope_change), samples_per_cell))
    assert 0 < kernel_error <= spacing / 4 * per_cell.max() + 1e-6
    fast = FastEmbedder.from_module(module, resolution=64)(x, y, t, p, HEIGHT, WIDTH)
    # each event adds time * k with time <= 1, so a pixel is off by at most count * kernel error
    counts = embed_fast("count2", x, y, t, p, HEIGHT, WIDTH)
    bound = np.concatenate([np.repeat(counts[:1], 5, 0), np.repeat(counts[1:], 5, 0)]) * (kernel_error + 1e-6)
    assert np.all(np.abs(fast - expected) <= bound + 1e-5)
    assert np.abs(fast - embed_fast("est", x, y, t, p, HEIGHT, WIDTH, bins=5)).max() > 0.1


def test_trilinear_table_reproduces_closed_form_kernel():
    x, y, t, p = random_events(2000, seed=4)
    closed = embed_fast("est", x, y, t, p, HEIGHT, WIDTH)
    tabled = embed_fast("est", x, y, t, p, HEIGHT, WIDTH, kernel=KernelTable.trilinear(9, 3))
    np.testing.assert_allclose(tabled, closed, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["est", "voxel2"])
def test_batch_of_different_lengths_matches_single_samples(name):
    module = make_representation(name)
    samples = [random_events(n, seed=n) for n in (500, 37, 0, 1200)]
    tensors = [as_tensor(*s) for s in samples]
    with torch.no_grad():
        batch = module(tensors, HEIGHT, WIDTH)
    assert batch.shape == (4, module.num_channels, HEIGHT, WIDTH)
    for k, sample in enumerate(samples):
        np.testing.assert_allclose(batch[k].numpy(), module_output(module, *sample), rtol=1e-6, atol=1e-6)
    assert not batch[2].any()
    windows = torch.tensor([[s[2].min(), s[2].max()] if len(s[2]) else [0, 1] for s in samples],
                           dtype=torch.float64)
    with torch.no_grad():
        np.testing.assert_allclose(module(tensors, HEIGHT, WIDTH, windows).numpy(), batch.numpy(), rtol=1e-6)


def test_gradients_reach_every_mlp_layer_including_spare_units():
    module = EventSpikeTensor(bins=9, hidden=(30, 30))
    x, y, t, p = random_events(800, seed=5)
    target = torch.randn(1, 18, HEIGHT, WIDTH)
    loss = (module([as_tensor(x, y, t, p)], HEIGHT, WIDTH) * target).sum()
    loss.backward()
    first, second, last = module.linear_layers
    for layer in (first, second, last):
        assert layer.weight.grad is not None and torch.isfinite(layer.weight.grad).all()
    assert first.weight.grad[:2].abs().sum() > 0
    assert second.weight.grad[0].abs().sum() > 0
    # spare second-layer units start with zero outgoing weight but live activations, so they learn
    assert last.weight.grad[0, 1:].abs().sum() > 0


def test_inputs_are_not_mutated():
    x, y, t, p = random_events(1000, seed=6)
    arrays = [a.copy() for a in (x, y, t, p)]
    tensor = as_tensor(x, y, t, p)
    tensor_copy = tensor.clone()
    for name in REPRESENTATIONS:
        with torch.no_grad():
            make_representation(name)([tensor], HEIGHT, WIDTH)
        embed_fast(name, x, y, t, p, HEIGHT, WIDTH)
    assert torch.equal(tensor, tensor_copy)
    for before, after in zip(arrays, (x, y, t, p)):
        np.testing.assert_array_equal(before, after)


@pytest.mark.parametrize("bins", [2, 5])
def test_voxel_grid_matches_tonic(bins):
    tonic = pytest.importorskip("tonic")
    x, y, t, p = random_events(3000, seed=7, margin=0)
    # tonic signs polarity only for an integer p field (a bool p stays unsigned)
    events = np.zeros(len(x), dtype=[("x", "<i8"), ("y", "<i8"), ("t", "<i8"), ("p", "<i8")])
    events["x"], events["y"], events["t"], events["p"] = x, y, t, p
    reference = tonic.transforms.ToVoxelGrid(sensor_size=(WIDTH, HEIGHT, 2), n_time_bins=bins)(events)
    reference = reference.reshape(bins, HEIGHT, WIDTH)
    assert reference.min() < 0 < reference.max()
    np.testing.assert_allclose(module_output(VoxelGrid(bins), x, y, t, p), reference, rtol=1e-5, atol=1e-5)
    fast = FastEmbedder.from_module(VoxelGrid(bins))(x, y, t, p, HEIGHT, WIDTH)
    np.testing.assert_allclose(fast, reference, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", REPRESENTATIONS)
def test_events_outside_the_grid_are_ignored(name):
    x, y, t, p = random_events(1500, seed=8, margin=4)
    window = (float(t.min()), float(t.max()))
    inside = (x >= 0) & (x < WIDTH) & (y >= 0) & (y < HEIGHT)
    assert 0 < inside.sum() < len(x)
    full = embed_fast(name, x, y, t, p, HEIGHT, WIDTH, *window)
    kept = embed_fast(name, x[inside], y[inside], t[inside], p[inside], HEIGHT, WIDTH, *window)
    np.testing.assert_array_equal(full, kept)
    module = make_representation(name)
    np.testing.assert_array_equal(module_output(module, x, y, t, p, window),
                                  module_output(module, x[inside], y[inside], t[inside], p[inside], window))


def test_float_coordinates_go_to_the_pixel_that_contains_them():
    x = np.array([2.7, -0.3, 16.99, 17.0, 3.0, np.nan])
    y = np.array([0.2, 1.0, 11.5, 1.0, 4.999, 2.0])
    t = np.arange(6, dtype=np.int64)
    p = np.ones(6, dtype=np.int64)
    image = embed_fast("count1", x, y, t, p, HEIGHT, WIDTH)[0]
    assert image.sum() == 3 and image[0, 2] == 1 and image[11, 16] == 1 and image[4, 3] == 1
    np.testing.assert_array_equal(module_output(make_representation("count1"), x, y, t, p)[0], image)


@pytest.mark.parametrize("name", REPRESENTATIONS)
def test_empty_event_sets_give_zeros(name):
    empty = np.zeros(0, dtype=np.int64)
    module = make_representation(name)
    fast = embed_fast(name, empty, empty, empty, empty, HEIGHT, WIDTH)
    assert fast.shape == (module.num_channels, HEIGHT, WIDTH) and not fast.any()
    assert not module_output(module, empty, empty, empty, empty).any()


def test_zero_length_window_maps_every_event_to_time_zero():
    x, y, _, p = random_events(300, seed=9, margin=0)
    t = np.full(len(x), 5_000_000, dtype=np.int64)
    assert not embed_fast("est", x, y, t, p, HEIGHT, WIDTH).any()
    voxel = embed_fast("voxel2", x, y, t, p, HEIGHT, WIDTH)
    counts = embed_fast("count2", x, y, t, p, HEIGHT, WIDTH)
    np.testing.assert_array_equal(voxel[0], counts[1] - counts[0])
    assert not voxel[1].any()
    np.testing.assert_array_equal(module_output(VoxelGrid(2), x, y, t, p), voxel)


def test_output_buffer_is_reused_and_overwritten():
    x, y, t, p = random_events(500, seed=10)
    out = np.full((18, HEIGHT, WIDTH), 7.0, dtype=np.float32)
    result = embed_fast("est", x, y, t, p, HEIGHT, WIDTH, out=out)
    assert result is out
    np.testing.assert_array_equal(out, embed_fast("est", x, y, t, p, HEIGHT, WIDTH))
    with pytest.raises(EventValidationError, match="out must be"):
        embed_fast("est", x, y, t, p, HEIGHT, WIDTH, out=np.zeros((2, HEIGHT, WIDTH), np.float32))


def test_bad_names_shapes_and_windows_raise_siamevent_errors():
    with pytest.raises(ConfigError, match="unknown representation"):
        make_representation("histogram")
    with pytest.raises(ConfigError, match="hidden"):
        EventSpikeTensor(hidden=(30,))
    with pytest.raises(EventValidationError, match="list of"):
        make_representation("count1")(torch.zeros(3, 4), HEIGHT, WIDTH)
    with pytest.raises(EventValidationError, match=r"events\[0\]"):
        make_representation("count1")([torch.zeros(3, 3)], HEIGHT, WIDTH)
    x, y, t, p = random_events(10)
    with pytest.raises(EventValidationError, match="t0 <= t1"):
        embed_fast("est", x, y, t, p, HEIGHT, WIDTH, t0=10, t1=5)
    with pytest.raises(EventValidationError, match="'y' has 9 events"):
        embed_fast("est", x, y[:9], t, p, HEIGHT, WIDTH)


def test_representation_config_builds_and_round_trips(tmp_path):
    config = RepresentationConfig.from_dict({"name": "est", "bins": 5, "hidden": [6, 4]})
    module = config.build()
    assert module.num_channels == config.num_channels == 10
    path = tmp_path / "representation.yaml"
    config.save(path)
    assert RepresentationConfig.load(path) == config
    with pytest.raises(ConfigError, match="unknown key"):
        RepresentationConfig.from_dict({"name": "est", "bin": 9})


def test_real_recording_fast_path_equals_module(shared_data):
    path = shared_data / "events" / "rpg_dynamic_translation_0.49s" / "events.txt"
    rows = np.loadtxt(path, max_rows=20000, ndmin=2)
    t = np.rint(rows[:, 0] * 1e6).astype(np.int64)
    x, y, p = (rows[:, k].astype(np.int64) for k in (1, 2, 3))
    height, width = 180, 240
    module = EventSpikeTensor()
    with torch.no_grad():
        expected = module([as_tensor(x, y, t, p)], height, width)[0].numpy()
    fast = embed_fast("est", x, y, t, p, height, width)
    np.testing.assert_allclose(fast, expected, rtol=1e-5, atol=1e-5)
    assert embed_fast("count1", x, y, t, p, height, width).sum() == len(x)



def split_into_chunks(monkeypatch, chunks=4):
    """Split even test-sized inputs into ``chunks`` chunks, the path large inputs take."""
    from siamevent.representations import fast

    monkeypatch.setattr(fast, "num_threads", lambda: chunks)
    monkeypatch.setattr(fast, "MIN_EVENTS_PER_THREAD", 1)



@pytest.mark.parametrize("order", ["sorted", "shuffled"])
@pytest.mark.parametrize("name", [*REPRESENTATIONS, "est table", "trained est table"])
def test_chunked_path_equals_single_chunk(monkeypatch, name, order):
    x, y, t, p = random_events(20000, seed=11)
    if order == "shuffled":
        perm = np.random.default_rng(0).permutation(len(x))
        x, y, t, p = x[perm], y[perm], t[perm], p[perm]
    if name.endswith("table"):
        embedder = FastEmbedder.from_module(perturbed_est() if name.startswith("trained") else EventSpikeTensor())
    else:
        embedder = FastEmbedder.from_name(name)
    # the default window, and one that leaves whole chunks of sorted events outside it
    windows = [(None, None), (float(t.min()) + 10_000, float(t.min()) + 30_000)]
    singles = [embedder(x, y, t, p, HEIGHT, WIDTH, *window) for window in windows]
    split_into_chunks(monkeypatch)
    # leave stale partials behind: a plane that a chunk writes but did not zero would show
    embedder(*random_events(20000, seed=12), HEIGHT, WIDTH)
    for window, single in zip(windows, singles):
        chunked = embedder(x, y, t, p, HEIGHT, WIDTH, *window, out=np.full_like(single, np.nan))
        if name.startswith("count"):
            np.testing.assert_array_equal(chunked, single)
        else:
            np.testing.assert_allclose(chunked, single, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kernel", [None, KernelTable.trilinear(9, 4)])
def test_time_sorted_chunks_reach_only_their_own_bins(kernel):
    x, y, t, p = random_events(1000, seed=13)
    embedder = FastEmbedder("est", 9, kernel)
    halves = [(float(t[:500].min()), float(t[:500].max())), (float(t[500:].min()), float(t[500:].max()))]
    reached = embedder._reached_planes(halves, 2, float(t.min()), float(t.max()))
    # bins 0..8 per polarity; the two halves meet near bin 4, so they share at most two bins
    assert reached[0, :3].all() and not reached[0, 6:9].any()
    assert reached[1, 6:9].all() and not reached[1, :3].any()
    np.testing.assert_array_equal(reached[:, :9], reached[:, 9:])
    assert (reached[0] & reached[1]).sum() <= 4
    everywhere = embedder._reached_planes([(float(t.min()), float(t.max()))] * 2, 2, float(t.min()), float(t.max()))
    assert everywhere.all()


def test_time_surface_keeps_each_pixels_latest_event_and_ignores_counts():
    from siamevent.representations import FastEmbedder

    surface = make_representation("surface2")
    # pixel (1, 0): OFF at t=0 then t=50; pixel (2, 1): ON at t=100, three times
    events = torch.tensor([[1, 0, 0, 0], [1, 0, 50, 0], [2, 1, 100, 1], [2, 1, 100, 1], [2, 1, 100, 1]],
                          dtype=torch.float32)
    out = surface([events], 2, 3, torch.tensor([[0.0, 100.0]]))[0]
    assert out[0, 0, 1].item() == pytest.approx(np.exp(-1.0))  # the later of the two, tau = 0.5
    assert out[1, 1, 2].item() == pytest.approx(1.0)  # three events at the window's end: still 1
    assert int((out > 0).sum()) == 2
    fast = FastEmbedder.from_module(surface)
    table = events.numpy()
    np.testing.assert_allclose(fast(*table.T, 2, 3, 0.0, 100.0), out.numpy(), rtol=1e-6)


def test_leaky_integration_sums_each_events_decay_from_the_windows_end():
    from siamevent.representations.images import DECAY_TAU_US

    decay = make_representation("decay2")
    # pixel (1, 0): OFF at the window's end and one time constant before it; pixel (2, 1): ON twice
    t1 = 3 * DECAY_TAU_US
    events = torch.tensor([[1, 0, t1, 0], [1, 0, t1 - DECAY_TAU_US, 0], [2, 1, t1, 1], [2, 1, t1, 1]],
                          dtype=torch.float64)
    out = decay([events], 2, 3, torch.tensor([[0.0, t1]], dtype=torch.float64))[0]
    assert out[0, 0, 1].item() == pytest.approx(1.0 + np.exp(-1.0))
    assert out[1, 1, 2].item() == pytest.approx(2.0)  # a sum, unlike the time surface
    assert int((out > 0).sum()) == 2
    # the decay is absolute: a window twice as long gives the same values to the same events
    longer = decay([events], 2, 3, torch.tensor([[-t1, t1]], dtype=torch.float64))[0]
    torch.testing.assert_close(longer, out)
    fast = FastEmbedder.from_module(decay)
    table = events.numpy()
    np.testing.assert_allclose(fast(*table.T, 2, 3, 0.0, t1), out.numpy(), rtol=1e-6)
