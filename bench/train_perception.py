#!/usr/bin/python3
"""The perception trainer of jobs/models/perception_trainer.cc written as a plain PyTorch
script: the baseline of `vabs bench perception` (run by Debian's /usr/bin/python3 with
python3-torch, the same libtorch).

Same network (jobs/models/perception_net.cc: encoder 16-32-48-64 with one basic block per
stage, FPN decoder of 32 channels, a classifier at stride 2 upsampled bilinearly to the image;
Hybrid adds CenterNet heads at stride 4), same loop: a batch of 16 drawn uniformly with
replacement, each image mirrored with probability 0.5 and given its own photometric draw
(per-channel tone curve as a lookup table, a colour matrix for hue and saturation, a 3x3 box
blur for a quarter, sensor noise for half, jobs/models/photometric.cc), micro-batches of 8
with gradient accumulation, channels-last weights and input, cross entropy on contiguous
upsampled logits, CenterNet's focal and L1 box losses on Gaussian-splatted targets, Adam.
The data is random images and labels (one 30x20 car box per image for Hybrid), as the C++
bench uses: the arithmetic does not depend on the content.

Prints one JSON line: images_per_s of the training loop over at least --seconds after one
warm-up step, and cpu_s, the process CPU time of that loop.
"""
import argparse
import json
import math
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from train_cilrs import BasicBlock  # the same ResNet basic block, beside this script

DETECTOR_CLASSES = 4
DETECTOR_STRIDE = 4


def upsample(x, like):
    return F.interpolate(x, size=like.shape[2:], mode='nearest')


class PerceptionNet(nn.Module):
    def __init__(self, seg_classes, detector, widths=(16, 32, 48, 64), d=32):
        super().__init__()
        w, d2 = widths, max(2, d // 2)
        self.stem = nn.Sequential(nn.Conv2d(3, w[0], 3, 2, 1, bias=False), nn.BatchNorm2d(w[0]),
                                  nn.ReLU())
        self.stages = nn.ModuleList([BasicBlock(w[s - 1], w[s], 2) for s in (1, 2, 3)])
        self.lateral = nn.ModuleList([nn.Conv2d(w[s], d, 1) for s in (1, 2, 3)])
        self.smooth4 = nn.Sequential(nn.Conv2d(d, d, 3, padding=1, bias=False),
                                     nn.BatchNorm2d(d), nn.ReLU())
        self.lateral2 = nn.Conv2d(w[0], d2, 1)
        self.smooth2 = nn.Sequential(nn.Conv2d(d2, d2, 3, padding=1, bias=False),
                                     nn.BatchNorm2d(d2), nn.ReLU())
        self.reduce4 = nn.Conv2d(d, d2, 1)
        self.classifier = nn.Conv2d(d2, seg_classes + 1, 1)
        self.det = None
        if detector:
            out = nn.Conv2d(d, DETECTOR_CLASSES + 4, 1)
            with torch.no_grad():
                out.bias[:DETECTOR_CLASSES].fill_(-2.19)
            self.det = nn.Sequential(nn.Conv2d(d, d, 3, padding=1), nn.ReLU(), out)

    def forward(self, x):
        c0 = self.stem(x)
        c1 = self.stages[0](c0)
        c2 = self.stages[1](c1)
        c3 = self.stages[2](c2)
        p = self.lateral[2](c3)
        p = self.lateral[1](c2) + upsample(p, c2)
        p = self.lateral[0](c1) + upsample(p, c1)
        f4 = self.smooth4(p)
        f2 = self.smooth2(self.lateral2(c0) + upsample(self.reduce4(f4), c0))
        seg = F.interpolate(self.classifier(f2).contiguous(), size=x.shape[2:], mode='bilinear',
                            align_corners=False)
        return seg, (self.det(f4) if self.det is not None else None)


def draw_photometric(rng):
    """One image's draw, with photometric.cc's ranges: the per-channel tone curve as a
    [3, 256] lookup table (centred values), the 3x3 colour matrix, blur, noise std."""
    exposure = math.exp(rng.uniform(math.log(0.45), math.log(1.6)))
    contrast = rng.uniform(0.55, 1.3)
    gamma = math.exp(rng.uniform(math.log(0.7), math.log(1.5)))
    t = rng.uniform(-0.22, 0.22)
    offset = rng.uniform(-12 / 255, 12 / 255)
    gain = np.array([1 + t, 1 + 0.2 * t, 1 - t]) * rng.uniform(0.94, 1.06, 3)
    saturation = rng.uniform(0.4, 1.5)
    hue = rng.uniform(-35, 35) * math.pi / 180
    noise = rng.uniform(0, 8 / 255) if rng.random() < 0.5 else 0.0
    blur = rng.random() < 0.25
    v = np.arange(256) / 255.0
    x = ((v ** gamma) - 0.5) * contrast + 0.5
    lut = np.clip(x[None, :] * exposure * gain[:, None] + offset, 0, 1) - 0.5
    c, s = math.cos(hue), math.sin(hue)
    k, q = (1 - c) / 3, s / math.sqrt(3)
    rot = np.array([[c + k, k - q, k + q], [k + q, c + k, k - q], [k - q, k + q, c + k]])
    sat = np.full((3, 3), (1 - saturation) / 3) + np.eye(3) * saturation
    return (torch.from_numpy(lut.astype(np.float32)), torch.from_numpy((rot @ sat).astype(np.float32)),
            blur, noise)


def augment(rgb, flip, draw):
    """rgb [H, W, 3] uint8 -> [H, W, 3] float in [-0.5, 0.5]."""
    lut, colour, blur, noise = draw
    if flip:
        rgb = rgb.flip(1)
    idx = rgb.long()
    x = torch.stack([lut[c][idx[..., c]] for c in range(3)], -1)
    x = (x @ colour.t()).clamp_(-0.5, 0.5)
    if blur:
        chw = F.pad(x.permute(2, 0, 1).unsqueeze(0), (1, 1, 1, 1), mode='replicate')
        x = F.avg_pool2d(chw, 3, stride=1)[0].permute(1, 2, 0)
    if noise > 0:
        x = (x + noise * (torch.rand_like(x) * 3.4641016 - 1.7320508)).clamp_(-0.5, 0.5)
    return x


def gaussian_radius(h, w, min_overlap=0.7):
    b1, c1 = h + w, w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(b1 * b1 - 4 * c1)) / 2
    b2, c2 = 2 * (h + w), (1 - min_overlap) * w * h
    r2 = (b2 + math.sqrt(b2 * b2 - 16 * c2)) / 2
    a3, b3, c3 = 4 * min_overlap, -2 * min_overlap * (h + w), (min_overlap - 1) * w * h
    r3 = (b3 + math.sqrt(b3 * b3 - 4 * a3 * c3)) / 2
    return min(r1, r2, r3)


def detection_targets(boxes, gh, gw):
    n = len(boxes)
    heat = np.zeros((n, DETECTOR_CLASSES, gh, gw), np.float32)
    size = np.zeros((n, 2, gh, gw), np.float32)
    off = np.zeros((n, 2, gh, gw), np.float32)
    mask = np.zeros((n, 1, gh, gw), np.float32)
    ys, xs = np.mgrid[0:gh, 0:gw]
    for b, image_boxes in enumerate(boxes):
        for c, x0, y0, x1, y1 in image_boxes:
            bw, bh = (x1 - x0) / DETECTOR_STRIDE, (y1 - y0) / DETECTOR_STRIDE
            cx, cy = 0.5 * (x0 + x1) / DETECTOR_STRIDE, 0.5 * (y0 + y1) / DETECTOR_STRIDE
            ix, iy = min(max(int(cx), 0), gw - 1), min(max(int(cy), 0), gh - 1)
            r = max(0, int(gaussian_radius(bh, bw)))
            sigma = (2 * r + 1) / 6
            g = np.exp(-((xs - ix) ** 2 + (ys - iy) ** 2) / (2 * sigma * sigma))
            g[(abs(xs - ix) > r) | (abs(ys - iy) > r)] = 0
            heat[b, c] = np.maximum(heat[b, c], g)
            heat[b, c, iy, ix] = 1
            size[b, :, iy, ix] = (bw, bh)
            off[b, :, iy, ix] = (cx - ix, cy - iy)
            mask[b, 0, iy, ix] = 1
    return [torch.from_numpy(a) for a in (heat, size, off, mask)]


def detection_loss(det, targets):
    heat_t, size_t, off_t, mask = targets
    p = torch.sigmoid(det[:, :DETECTOR_CLASSES]).clamp(1e-4, 1 - 1e-4)
    pos = heat_t.eq(1).float()
    neg_weight = torch.pow(1 - heat_t, 4)
    pos_loss = (torch.log(p) * torch.pow(1 - p, 2) * pos).sum()
    neg_loss = (torch.log(1 - p) * torch.pow(p, 2) * neg_weight * (1 - pos)).sum()
    focal = -(pos_loss + neg_loss) / pos.sum().clamp_min(1)
    msum = mask.sum().clamp_min(1)
    size_loss = ((det[:, DETECTOR_CLASSES:DETECTOR_CLASSES + 2] - size_t).abs() * mask).sum() / msum
    off_loss = ((det[:, DETECTOR_CLASSES + 2:] - off_t).abs() * mask).sum() / msum
    return focal + 0.1 * size_loss + off_loss


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--kind', choices=['standard', 'hybrid'], default='standard')
    ap.add_argument('--width', type=int, default=200)
    ap.add_argument('--height', type=int, default=88)
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--batch', type=int, default=16)
    ap.add_argument('--micro-batch', type=int, default=8)
    ap.add_argument('--seconds', type=float, default=3)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(1)
    rng = np.random.default_rng(7)
    hybrid = a.kind == 'hybrid'
    seg_classes = 2 if hybrid else 6
    h, w = a.height, a.width
    images = torch.from_numpy(rng.integers(0, 256, (64, h, w, 3), dtype=np.uint8))
    labels = torch.from_numpy(rng.integers(0, seg_classes + 1, (64, h, w)))
    conv = lambda n: (n + 2 - 3) // 2 + 1
    gh, gw = conv(conv(h)), conv(conv(w))
    net = PerceptionNet(seg_classes, hybrid).to(memory_format=torch.channels_last)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)

    def step():
        chosen = rng.integers(0, 64, a.batch)
        flips = rng.random(a.batch) < 0.5
        draws = [draw_photometric(rng) for _ in range(a.batch)]
        opt.zero_grad()
        for start in range(0, a.batch, a.micro_batch):
            part = range(start, min(a.batch, start + a.micro_batch))
            x = torch.stack([augment(images[chosen[i]], flips[i], draws[i]) for i in part])
            x = x.permute(0, 3, 1, 2)  # channels-last strides
            seg_t = torch.stack([labels[chosen[i]].flip(1) if flips[i] else labels[chosen[i]]
                                 for i in part])
            seg, det = net(x)
            loss = F.cross_entropy(seg, seg_t)
            if hybrid:
                boxes = [[(0, w - 40, 10, w - 10, 30) if flips[i] else (0, 10, 10, 40, 30)]
                         for i in part]
                loss = loss + detection_loss(det, detection_targets(boxes, gh, gw))
            (loss * (len(part) / a.batch)).backward()
        opt.step()

    step()
    images_done = 0
    cpu0, t0 = time.process_time(), time.perf_counter()
    while True:
        step()
        images_done += a.batch
        if time.perf_counter() - t0 >= a.seconds:
            break
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    print(json.dumps({'images_per_s': images_done / wall, 'cpu_s': cpu, 'images': images_done,
                      'torch': torch.__version__}))


if __name__ == '__main__':
    main()
