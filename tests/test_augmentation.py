"""Training augmentation (bench.training.data): what each camera effect does to images whose
answer is known, and that a sample's draw is reproducible."""
import pytest
import torch

from bench.training.data import augment_sample, camera_effects, gaussian_blur, jitter_colours, vignette


def test_vignette_darkens_the_corners_not_the_centre():
    grey = torch.full((1, 3, 41, 61), 0.5)
    out = vignette(grey, 0.4)
    assert out[0, :, 20, 30].tolist() == pytest.approx([0.5] * 3)  # r = 0
    assert out[0, 0, 0, 0].item() == pytest.approx(0.5 * (1 - 0.4))  # r = 1 at a corner


def test_blur_keeps_the_mean_and_smooths_a_checkerboard():
    y, x = torch.meshgrid(torch.arange(32), torch.arange(32), indexing="ij")
    board = ((x + y) % 2).float().expand(3, 32, 32).contiguous()
    out = gaussian_blur(board, 1.0)
    assert out.shape == board.shape
    assert out.mean().item() == pytest.approx(board.mean().item(), abs=1e-3)
    assert out[:, 4:-4, 4:-4].std().item() < 0.1 * board.std().item()


def test_camera_effects_stay_in_range_and_add_per_image_noise():
    g = torch.Generator().manual_seed(3)
    imgs = torch.full((3, 3, 24, 32), 0.5)
    out = camera_effects(imgs, g)
    assert out.shape == imgs.shape and out.min() >= 0.0 and out.max() <= 1.0
    # the centre 8 x 8 (vignetting below 1 %): views differ by their own noise, not by a shared pattern
    centre = out[:, :, 8:16, 12:20]
    assert not torch.allclose(centre[0], centre[1])


def test_strong_augmentation_is_reproducible_and_differs_from_basic():
    torch.manual_seed(0)
    sample = {"ref_img": torch.rand(3, 16, 16), "src_imgs": torch.rand(2, 3, 16, 16),
              "ref_to_src": torch.eye(4).expand(2, 4, 4).clone()}
    a = augment_sample(sample, torch.Generator().manual_seed(7), "strong")
    b = augment_sample(sample, torch.Generator().manual_seed(7), "strong")
    basic = augment_sample(sample, torch.Generator().manual_seed(7), "basic")
    assert torch.equal(a["ref_img"], b["ref_img"]) and torch.equal(a["src_imgs"], b["src_imgs"])
    assert not torch.allclose(a["ref_img"], basic["ref_img"])
    # basic is exactly the exposure / colour-balance jitter of the shipped models' recipes
    again = jitter_colours(torch.cat([sample["ref_img"][None], sample["src_imgs"]]), torch.Generator().manual_seed(7))
    assert torch.equal(basic["ref_img"], again[0])


def test_photometric_is_checked():
    from methods.volumetric.config import TrainConfig

    with pytest.raises(ValueError, match="photometric must be one of basic, strong"):
        TrainConfig(photometric="heavy")
