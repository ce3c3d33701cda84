"""Feature backends of delta_feat (paper eq. 8): DINOv2 plumbing (random tiny model, local dir, local HF cache),
the weight-free fallback's illumination robustness and texture sensitivity, bilinear sampling, and errors."""

import logging
import math
import socket

import pytest
import torch
import torch.nn.functional as F

from plenoci_ns.change.features import (
    FALLBACK_NAME,
    IMAGENET_MEAN,
    IMAGENET_STD,
    RANDOM_INIT_NAME,
    FeatureBackendError,
    FeatureConfig,
    FeatureExtractor,
    cosine_dissimilarity,
    grid_size,
)

transformers = pytest.importorskip("transformers")


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def no_network(monkeypatch):
    """Fail any attempt to resolve a host name (nothing may be downloaded)."""
    def refuse(*a, **k):
        raise AssertionError(f"network access attempted: getaddrinfo{a[:2]}")
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


def tiny_dinov2(seed=0, registers=0):
    torch.manual_seed(seed)
    kw = dict(hidden_size=48, num_hidden_layers=2, num_attention_heads=2, intermediate_size=96, patch_size=14,
              image_size=56)
    if registers:
        return transformers.Dinov2WithRegistersModel(transformers.Dinov2WithRegistersConfig(num_register_tokens=registers, **kw))
    return transformers.Dinov2Model(transformers.Dinov2Config(**kw))


def texture(H, W, seed, blob=4, lo=0.2, hi=0.8):
    """Smooth random grey texture [H, W, 3] in [lo, hi] with features of ~`blob` pixels."""
    g = torch.Generator().manual_seed(seed)
    n = torch.rand(1, 1, max(2, H // blob), max(2, W // blob), generator=g)
    n = F.interpolate(n, size=(H, W), mode="bicubic", align_corners=False)[0, 0]
    n = (n - n.min()) / (n.max() - n.min())
    return (lo + (hi - lo) * n)[..., None].expand(H, W, 3).contiguous()


# ------------------------------------------------------------------------------------------------- basics


def test_cosine_dissimilarity_values():
    a = torch.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.0]])
    b = torch.tensor([[3.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [math.cos(math.pi / 3), math.sin(math.pi / 3)], [0.0, 0.0]])
    d = cosine_dissimilarity(a, b)
    assert d.shape == (5,)
    assert d.tolist() == pytest.approx([0.0, 1.0, 1.0, 0.5, 1.0], abs=1e-6)  # anti-parallel clamped to 1
    x = torch.randn(4, 3, 7)
    assert cosine_dissimilarity(x, x, dim=1).max() < 1e-6 and cosine_dissimilarity(x, x, dim=1).shape == (4, 7)


def test_grid_size_multiples_of_patch_keep_aspect():
    assert grid_size((70, 100), 112, 14) == (84, 112)       # 70 * 1.12 = 78.4 -> 6 patches
    assert grid_size((480, 640), 448, 14) == (336, 448)
    assert grid_size((5, 1000), 448, 14) == (14, 448)       # at least one patch
    assert grid_size((100, 60), 0, 14) == (98, 56)          # native size, rounded


def test_fallback_shapes_unit_norm_deterministic_and_batched():
    fe = FeatureExtractor(FeatureConfig(backend="fallback", long_side=224))
    assert fe.name == f"fallback:{FALLBACK_NAME}x4" and fe.backend == "fallback" and fe.fallback_reason is None
    assert FeatureExtractor(FeatureConfig(backend="fallback", fallback_chroma_weight=1.0)).name == f"fallback:{FALLBACK_NAME}"
    img = texture(96, 128, 0)
    f = fe.dense(img)
    assert f.shape == (12, 16, 85) and f.dtype == torch.float32
    assert torch.allclose(f.norm(dim=-1), torch.ones(12, 16), atol=1e-5)
    assert torch.equal(f, fe.dense(img.clone()))
    fb = fe.dense(torch.stack([img, texture(96, 128, 1)]))
    assert fb.shape == (2, 12, 16, 85) and torch.allclose(fb[0], f, atol=1e-6)
    flat = fe.dense(torch.full((96, 128, 3), 0.3))
    assert torch.isfinite(flat).all() and cosine_dissimilarity(flat, fe.dense(torch.full((96, 128, 3), 0.9))).max() < 1e-6
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        fe.dense(torch.zeros(3, 96, 128))


# ------------------------------------------------------------------------------------------------- fallback robustness


def test_fallback_sees_a_repaint_of_equal_brightness_but_not_a_global_tint():
    H, W = 192, 256
    grey = texture(H, W, 0, 16)
    red, green = torch.tensor([0.8, 0.3, 0.2]), torch.tensor([0.3, 0.6, 0.3])
    luma = torch.tensor([0.299, 0.587, 0.114])
    green = green * float((red * luma).sum() / (green * luma).sum())  # same brightness as the red
    img = grey * 0.5 + 0.25
    a, b = img.clone(), img.clone()
    a[60:130, 90:170] = img[60:130, 90:170] * red / 0.5  # textured red square, repainted green in b
    b[60:130, 90:170] = img[60:130, 90:170] * green / 0.5
    tint = a * torch.tensor([1.1, 1.0, 0.8])  # warmer light over the whole image
    for w, seen in ((FeatureConfig().fallback_chroma_weight, True), (1.0, True), (0.0, False)):
        fe = FeatureExtractor(FeatureConfig(backend="fallback", fallback_chroma_weight=w))
        fa = fe.dense(a)
        d_paint = cosine_dissimilarity(fa, fe.dense(b))
        d_tint = cosine_dissimilarity(fa, fe.dense(tint))
        inside = d_paint[9:15, 12:20]  # cells whose window lies inside the square (8 px cells here)
        print(f"chroma weight {w}: repaint {float(inside.mean()):.3f}, global tint mean {float(d_tint.mean()):.4f}")
        assert float(d_tint.mean()) < 0.01
        if seen:
            assert float(inside.mean()) > 0.2 and float(inside.mean()) > 20 * float(d_tint.mean())
        else:
            assert float(inside.mean()) < 0.02  # the grey-only descriptor is colour-blind


@pytest.mark.parametrize("blob", [4, 16])
def test_fallback_ignores_global_gain_offset_but_sees_texture_change(blob):
    fe = FeatureExtractor(FeatureConfig(backend="fallback"))
    H, W = 192, 256
    img = texture(H, W, 0, blob)
    f0 = fe.dense(img)
    lit = 0.6 * img + 0.15                        # darker and lower contrast, no clipping
    assert (lit - img).abs().mean() > 0.05        # a large change for an RGB L1 term
    d_light = cosine_dissimilarity(f0, fe.dense(lit))
    # a texture change in the right half, same grey range
    tex = img.clone()
    tex[:, W // 2:] = texture(H, W, 1, blob)[:, W // 2:]
    d_tex = cosine_dissimilarity(f0, fe.dense(tex))
    w = d_tex.shape[1]
    changed, kept = d_tex[:, w // 2 + 1:], d_tex[:, : w // 2 - 1]  # cells whose window is inside one half
    assert d_light.mean() < 0.015 and d_light.max() < 0.05
    assert changed.mean() > 0.4 and changed.mean() > 20 * d_light.mean()
    assert kept.max() < 1e-4
    # versus unit-norm raw grey patches (no mean removal, no gradients): those shrug off the lighting change too, but
    # barely see the texture change, so the fallback separates the two far better
    def raw(x):
        p = F.avg_pool2d(x[..., 0][None, None], 4)[0, 0].unfold(0, 7, 7).unfold(1, 7, 7).flatten(2)
        return F.normalize(p, dim=-1)

    r_light = cosine_dissimilarity(raw(img), raw(lit)).mean()
    r_changed = cosine_dissimilarity(raw(img), raw(tex))[:, raw(img).shape[1] // 2 + 1:].mean()
    assert changed.mean() / d_light.mean() > 3 * (r_changed / r_light)


def test_fallback_flat_regions_do_not_amplify_noise():
    fe = FeatureExtractor(FeatureConfig(backend="fallback"))
    g = torch.Generator().manual_seed(3)
    flat = torch.full((192, 256, 3), 0.5)
    noisy = (flat + torch.randn(192, 256, 1, generator=g) * (2 / 255)).clamp(0, 1).expand(192, 256, 3)
    d_noise = cosine_dissimilarity(fe.dense(flat), fe.dense(noisy))
    d_tex = cosine_dissimilarity(fe.dense(flat), fe.dense(texture(192, 256, 0)))
    assert d_noise.mean() < 0.06 and d_tex.mean() > 0.5


# ------------------------------------------------------------------------------------------------- sampling


def test_sample_bilinear_at_pixel_centres():
    f = torch.zeros(2, 2, 4)
    f[0, 0, 0] = f[0, 1, 1] = f[1, 0, 2] = f[1, 1, 3] = 1.0      # one basis vector per cell
    # 4x4 image, 2x2 grid: cell (i, j) centre at pixel coordinate (2j + 1, 2i + 1)
    xy = torch.tensor([[1.0, 1.0], [3.0, 1.0], [1.0, 3.0], [0.5, 0.5], [2.0, 1.0], [1.5, 1.0], [2.0, 2.0]])
    s = FeatureExtractor.sample(f, xy, (4, 4))
    assert s.shape == (7, 4)
    e = torch.eye(4)
    assert torch.allclose(s[0], e[0]) and torch.allclose(s[1], e[1]) and torch.allclose(s[2], e[2])
    assert torch.allclose(s[3], e[0])                              # outside the outer centres: border cell
    assert torch.allclose(s[4], F.normalize(torch.tensor([0.5, 0.5, 0, 0]), dim=0), atol=1e-6)
    assert torch.allclose(s[5], F.normalize(torch.tensor([0.75, 0.25, 0, 0]), dim=0), atol=1e-6)
    assert torch.allclose(s[6], torch.full((4,), 0.5), atol=1e-6)  # renormalised mean of four
    assert torch.allclose(s.norm(dim=-1), torch.ones(7))
    # non-square: a 6x4 (HxW) image over a 3x2 grid; pixel centre (col 1, row 4) = (1.5, 4.5)
    g = torch.eye(6).view(3, 2, 6)  # cell (i, j) holds basis vector 2i + j
    v = FeatureExtractor.sample(g, torch.tensor([[1.5, 4.5]]), (6, 4))
    # x: (1.5 / 4) * 2 - 0.5 = 0.25 -> columns 0/1 at 0.75/0.25; y: (4.5 / 6) * 3 - 0.5 = 1.75 -> rows 1/2 at .25/.75
    want = torch.zeros(6)
    want[2], want[3], want[4], want[5] = 0.25 * 0.75, 0.25 * 0.25, 0.75 * 0.75, 0.75 * 0.25
    assert torch.allclose(v[0], F.normalize(want, dim=0), atol=1e-6)


# ------------------------------------------------------------------------------------------------- DINOv2 plumbing


def _reference_patch_tokens(model, rgb, hw):
    """Independent reference: resize, ImageNet-normalise, run, drop the CLS (+registers), reshape, normalise."""
    x = rgb.permute(2, 0, 1)[None]
    x = F.interpolate(x, size=hw, mode="bilinear", align_corners=False, antialias=hw[0] < rgb.shape[0])
    x = (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        out = model(pixel_values=x).last_hidden_state[0]
    h, w = hw[0] // 14, hw[1] // 14
    reg = getattr(model.config, "num_register_tokens", 0)
    assert out.shape[0] == 1 + reg + h * w
    return F.normalize(out[1 + reg:].reshape(h, w, -1), dim=-1)


@pytest.mark.parametrize("registers", [0, 4])
def test_dinov2_random_tiny_model_plumbing(registers, no_network):
    model = tiny_dinov2(registers=registers)
    fe = FeatureExtractor(FeatureConfig(backend="dinov2", long_side=112, device="cpu"), model=model)
    assert fe.name == RANDOM_INIT_NAME and fe.backend == "dinov2" and fe.patch_size == 14
    img = texture(70, 100, 0)
    f = fe.dense(img)
    assert f.shape == (6, 8, 48)                                   # (84, 112) input / 14
    assert torch.allclose(f.norm(dim=-1), torch.ones(6, 8), atol=1e-5)
    assert torch.equal(f, fe.dense(img))                           # deterministic (eval mode)
    ref = _reference_patch_tokens(model, img, (84, 112))
    assert torch.allclose(f, ref, atol=1e-5)
    # the normalisation matters: without ImageNet mean/std the features differ
    with torch.no_grad():
        raw = model(pixel_values=F.interpolate(img.permute(2, 0, 1)[None], size=(84, 112), mode="bilinear",
                                               align_corners=False)).last_hidden_state[0, 1 + registers:]
    assert cosine_dissimilarity(F.normalize(raw.reshape(6, 8, -1), dim=-1), f).mean() > 1e-3
    pix = torch.tensor([[0.5, 0.5], [99.5, 69.5]])
    s = fe.sample(f, pix, (70, 100))
    assert torch.allclose(s[0], f[0, 0], atol=1e-6) and torch.allclose(s[1], f[-1, -1], atol=1e-6)


def test_dinov2_from_local_directory_and_local_hf_cache(tmp_path, monkeypatch, no_network):
    model = tiny_dinov2(seed=1)
    d = tmp_path / "dinov2-tiny"
    model.save_pretrained(d)
    img = texture(56, 84, 2)
    want = FeatureExtractor(FeatureConfig(long_side=84, device="cpu"), model=model).dense(img)
    fe = FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model=str(d), long_side=84, device="cpu"))
    assert fe.name == f"dinov2:{d}" and fe.fallback_reason is None
    assert torch.allclose(fe.dense(img), want, atol=1e-6)
    auto = FeatureExtractor(FeatureConfig(backend="auto", dinov2_model=str(d), long_side=84, device="cpu"))
    assert auto.backend == "dinov2"
    # a hub id resolved from a local Hugging Face cache (the layout huggingface_hub writes), no network
    snap = tmp_path / "hub" / "models--plenoci--tiny-dinov2" / "snapshots" / "0123abc"
    snap.mkdir(parents=True)
    for p in d.iterdir():
        (snap / p.name).write_bytes(p.read_bytes())
    (tmp_path / "hub" / "models--plenoci--tiny-dinov2" / "refs").mkdir()
    (tmp_path / "hub" / "models--plenoci--tiny-dinov2" / "refs" / "main").write_text("0123abc")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    hub = FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model="plenoci/tiny-dinov2", long_side=84, device="cpu"))
    assert hub.name == "dinov2:plenoci/tiny-dinov2"
    assert torch.allclose(hub.dense(img), want, atol=1e-6)


def test_auto_falls_back_with_a_warning_and_dinov2_raises_with_the_fix(tmp_path, monkeypatch, caplog, no_network):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty-hub"))
    with caplog.at_level(logging.WARNING, logger="plenoci_ns.change.features"):
        fe = FeatureExtractor(FeatureConfig(backend="auto", dinov2_model="facebook/dinov2-small"))
    assert fe.backend == "fallback" and fe.name == f"fallback:{FALLBACK_NAME}x4"
    assert "facebook/dinov2-small" in fe.fallback_reason
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(FALLBACK_NAME in m and "DINOv2 is unavailable" in m for m in msgs)
    with pytest.raises(FeatureBackendError) as ei:
        FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model="facebook/dinov2-small"))
    msg = str(ei.value)
    assert "cannot be downloaded" in msg and "HF_HOME" in msg and "dinov2_model=DIR" in msg
    assert str(tmp_path / "empty-hub") in msg
    with pytest.raises(FeatureBackendError, match=r"nope.*not found"):
        FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model=str(tmp_path / "nope")))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text('{"model_type": "dinov2"}')
    with pytest.raises(FeatureBackendError, match=r"could not be loaded from .*broken.*model.safetensors"):
        FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model=str(broken)))
    (broken / "config.json").write_text('{"model_type": "bert"}')
    with pytest.raises(FeatureBackendError, match="not a DINOv2 model"):
        FeatureExtractor(FeatureConfig(backend="dinov2", dinov2_model=str(broken)))
    with pytest.raises(ValueError, match="backend must be"):
        FeatureExtractor(FeatureConfig(backend="dino"))


@pytest.mark.gpu
def test_cuda_matches_cpu():
    img = texture(96, 128, 0)
    for kw in (dict(backend="fallback"), dict(backend="dinov2")):
        model = tiny_dinov2() if kw["backend"] == "dinov2" else None
        cpu = FeatureExtractor(FeatureConfig(device="cpu", long_side=224, **kw), model=model).dense(img)
        model = tiny_dinov2() if kw["backend"] == "dinov2" else None
        cuda = FeatureExtractor(FeatureConfig(device="cuda", long_side=224, **kw), model=model)
        a, b = cuda.dense(img.cuda()), cuda.dense(img.cuda())
        assert a.device.type == "cuda" and torch.equal(a, b)
        assert cosine_dissimilarity(a.cpu(), cpu).max() < 1e-3
