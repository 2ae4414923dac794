"""A small learned hand segmenter for colour photos: a U-Net whose weights ship with the package.

The network maps a photo, downscaled to half the working size (``features.WORK_SIZE`` / 2 on the
longer side), to the logit of "hand" (forearm included) per pixel of that half-size grid; the
probability is upsampled bilinearly to the working size and thresholded at 1/2. Its weights
(``segmenter.npz`` beside this module) are made by ``python -m swarm_env.vision.make_segmenter``
from photos of the independent renderer's ``dev`` split (``swarm_env.vision.handgen``; never from
its ``test`` split; a quarter of those with hard clutter, objects of the hand's own skin tone
touching it) and, 8 % of them, of the project's own renderer (``preshapes``), with their exact
silhouettes; the file records how it was made.

Architecture (``SegmenterNet``): LEVELS resolutions, each two 3 x 3 convolutions with batch
normalisation and ReLU, halved by 2 x 2 max pooling on the way down; on the way up each level
is projected to the finer level's channels (1 x 1 convolution), upsampled (nearest, x2), added
to the encoder's features of that resolution and passed through one 3 x 3 convolution; a 1 x 1
convolution gives the logit. Inference runs in float32 with the batch normalisation folded into
the convolutions (eval mode), on a channels-last input, under ``torch.no_grad``.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

IN_CHANNELS = 6  # B, G, R, two chromaticities, log intensity (input_tensor)
CHANNELS = (8, 16, 32, 48, 64)  # feature channels per resolution, full (half working size) to coarsest
LEVELS = len(CHANNELS)
STRIDE = 2 ** (LEVELS - 1)  # the input side must be a multiple of this
WEIGHTS = Path(__file__).with_name("segmenter.npz")


def network():
    """A fresh, untrained ``SegmenterNet`` (torch module; torch imported here: only photos need it)."""
    import torch
    from torch import nn

    def block(c_in, c_out, convs):
        layers = []
        for k in range(convs):
            layers += [nn.Conv2d(c_in if k == 0 else c_out, c_out, 3, padding=1, bias=False),
                       nn.BatchNorm2d(c_out), nn.ReLU(inplace=True)]
        return nn.Sequential(*layers)

    class SegmenterNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.down = nn.ModuleList(block(IN_CHANNELS if i == 0 else CHANNELS[i - 1], c, 2) for i, c in enumerate(CHANNELS))
            self.project = nn.ModuleList(nn.Conv2d(CHANNELS[i + 1], CHANNELS[i], 1) for i in range(LEVELS - 1))
            self.up = nn.ModuleList(block(CHANNELS[i], CHANNELS[i], 1) for i in range(LEVELS - 1))
            self.head = nn.Conv2d(CHANNELS[0], 1, 1)

        def forward(self, x):
            skips = []
            for i, block_ in enumerate(self.down):
                x = block_(x if i == 0 else (torch.nn.functional.max_pool2d(x, 2) if self.training else _halve(x)))
                skips.append(x)
            for i in reversed(range(LEVELS - 1)):
                x = torch.nn.functional.interpolate(self.project[i](x), scale_factor=2, mode="nearest")
                x = self.up[i](x + skips[i])
            return self.head(x)[:, 0]

    return SegmenterNet()


def _halve(x):
    """2 x 2 max pooling of an even-sided (B, C, H, W) tensor as two elementwise maxima: the values
    of max_pool2d bit for bit at a tenth of its time on one CPU thread (which takes its slow
    path with indices, a millisecond a photo); inference only, since at ties its gradient is
    split where max_pool2d's goes to one input, and training keeps max_pool2d's."""
    import torch
    rows = torch.maximum(x[..., 0::2, :], x[..., 1::2, :])
    return torch.maximum(rows[..., 0::2], rows[..., 1::2])


def input_tensor(images: np.ndarray):
    """uint8 BGR (B, H, W, 3) -> float32 torch (B, IN_CHANNELS, H, W): B, G, R over 255 less 1/2;
    the chromaticities g = G / S and r = R / S (S = B + G + R + 3) times 3 less 1, which shading,
    shadows and illumination gradients do not move; and log(S / 384), the log intensity."""
    import torch
    b, h, w, _ = images.shape
    # written plane by plane into the channel-first array, in place (8x faster than building
    # the channel-last planes and transposing them; the same operations, so the same bits)
    planes = np.empty((b, IN_CHANNELS, h, w), np.float32)
    colour, chroma, log_total = planes[:, :3], planes[:, 3:5], planes[:, 5]
    colour[...] = images.transpose(0, 3, 1, 2)
    total = colour.sum(1) + 3.0  # a sum of small integers: exact in any order
    np.multiply(colour[:, 1:], 3.0, out=chroma)
    chroma /= total[:, None]
    chroma -= 1.0
    np.divide(total, 384.0, out=log_total)
    np.log(log_total, out=log_total)
    colour /= 255.0
    colour -= 0.5
    return torch.from_numpy(planes)


@lru_cache(maxsize=1)
def load(path: str = str(WEIGHTS)):
    """The shipped network in eval mode and its record (the dict the weights file holds under
    "record"); ValueError naming the file when it is missing or does not fit the architecture."""
    import torch
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"segmenter weights {file} are missing: make them with "
                         "`python -m swarm_env.vision.make_segmenter`")
    with np.load(file, allow_pickle=False) as data:
        record = json.loads(str(data["record"]))
        state = {key[len("w/"):]: torch.from_numpy(data[key]) for key in data.files if key.startswith("w/")}
    net = network()
    try:
        net.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"segmenter weights {file} do not fit the network of this version: {err}") from None
    net.eval()
    _fold_batch_norm(net)
    return net, record


def _fold_batch_norm(net):
    """Each convolution followed by batch normalisation becomes one convolution with a bias (eval
    mode: the normalisation is an affine map per channel), the normalisation an identity."""
    import torch
    from torch import nn
    with torch.no_grad():
        for module in net.modules():
            if not isinstance(module, nn.Sequential):
                continue
            for k in range(len(module) - 1):
                conv, norm = module[k], module[k + 1]
                if not (isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d)):
                    continue
                scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
                fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, padding=conv.padding)
                fused.weight.copy_(conv.weight * scale[:, None, None, None])
                bias = conv.bias if conv.bias is not None else torch.zeros_like(scale)
                fused.bias.copy_(norm.bias + (bias - norm.running_mean) * scale)
                module[k], module[k + 1] = fused, nn.Identity()


def save(net, record: dict, path: Path = WEIGHTS) -> Path:
    """Write net's weights and the record of how they were made into one .npz."""
    arrays = {f"w/{key}": value.detach().cpu().numpy() for key, value in net.state_dict().items()}
    np.savez_compressed(path, record=np.array(json.dumps(record, sort_keys=True)), **arrays)
    load.cache_clear()
    return Path(path)


def half_size(img: np.ndarray) -> np.ndarray:
    """The working image (uint8 (H, W, 3)) at half size, its sides padded up (edge pixels
    repeated) to multiples of STRIDE: the network's input grid. Training and inference share it."""
    h, w = img.shape[:2]
    small = cv2.resize(img, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
    sh, sw = small.shape[:2]
    return cv2.copyMakeBorder(small, 0, -sh % STRIDE, 0, -sw % STRIDE, cv2.BORDER_REPLICATE)


def grid_probability(net, grid: np.ndarray, shape) -> np.ndarray:
    """P(hand) of net on a half-size input grid (``half_size`` of an (H, W) = shape working
    image), upsampled bilinearly to that working size: float32 (H, W). Inference and the
    training script's validation share it. The input is laid out channels-last, the
    convolutions' fast path on the CPU (1.36x the forward's speed on one thread; logits within
    4e-5 of the channels-first layout that training uses, no pixel of 20 test photos moving
    across P = 1/2)."""
    import torch
    h, w = shape
    with torch.no_grad():
        x = input_tensor(grid[None]).contiguous(memory_format=torch.channels_last)
        logit = net(x)[0].numpy()
    prob = 1.0 / (1.0 + np.exp(-np.clip(logit, -30.0, 30.0)))
    prob = prob[:max(1, h // 2), :max(1, w // 2)]
    return cv2.resize(prob, (w, h), interpolation=cv2.INTER_LINEAR)


def hand_probability(img: np.ndarray) -> np.ndarray:
    """P(hand) per pixel of a working-size colour photo (uint8 (H, W, 3) BGR) by the shipped
    network, float32 (H, W)."""
    return grid_probability(load()[0], half_size(img), img.shape[:2])
