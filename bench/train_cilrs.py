#!/usr/bin/python3
"""The CILRS trainer of jobs/train_policy.cc written as a plain PyTorch script: the baseline of
`vabs bench train` (run by Debian's /usr/bin/python3 with python3-torch, the same libtorch).

Same network (jobs/models/cilrs.cc, resnet_small), loss (weights 0.5/0.45/0.05, 0.95/0.05),
Adam, batch (120 as micro-batches of 30 with gradient accumulation, channels_last), one-hot
input built per micro-batch from the uint8 label maps, uniform sampling with replacement,
validation on up to 600 samples every max(25, iterations/20) iterations and at the end, a
checkpoint every 60 s. Reads the raw dataset `vabs bench train` exports (layout below) and
prints one JSON line: samples_per_s of the training loop (data loading and model building not
timed, as in the C++ job's samples_per_s) and cpu_s, the process CPU time of that loop.

Raw layout (little endian): magic b"VABSRAW1"; int32 n_train, n_val, width, height, classes;
uint8 labels[n][height][width] (255 = outside the class set); float32 speed_mps[n];
uint8 command[n]; float32 controls[n][3] (steer, throttle, brake). Training samples first.
"""
import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

SPEED_NORM = 12.0
MICRO_BATCH = 30


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False),
                                      nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (self.down(x) if self.down is not None else x))


def mlp(sizes, dropout, last_plain):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        last = i + 2 == len(sizes)
        if last and last_plain:
            break
        layers.append(nn.ReLU())
        if dropout > 0 and not last:
            layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class CilrsNet(nn.Module):
    """resnet_small: stem 5x5/2 16 ch, one BasicBlock per stage 16-32-64-128, the last feature
    map flattened (the paper's "we flatten the output of the embedding branch")."""

    def __init__(self, in_channels, width, height, dropout=0.5):
        super().__init__()
        layers = [nn.Conv2d(in_channels, 16, 5, stride=2, padding=2, bias=False),
                  nn.BatchNorm2d(16), nn.ReLU()]
        cin = 16
        for stage, cout in enumerate([16, 32, 64, 128]):
            layers.append(BasicBlock(cin, cout, 2 if stage > 0 else 1))
            cin = cout
        layers.append(nn.Flatten())
        self.backbone = nn.Sequential(*layers)
        conv_out = lambda n, k, s, p: (n + 2 * p - k) // s + 1
        h, w = conv_out(height, 5, 2, 2), conv_out(width, 5, 2, 2)
        for _ in range(3):
            h, w = conv_out(h, 3, 2, 1), conv_out(w, 3, 2, 1)
        self.image_fc = nn.Linear(cin * h * w, 512)
        self.speed_in = mlp([1, 128, 128], 0.0, False)
        self.join = mlp([512 + 128, 512], 0.0, False)
        self.branches = nn.ModuleList([mlp([512, 256, 256, 3], dropout, True) for _ in range(4)])
        self.speed_head = mlp([512, 256, 256, 1], dropout, True)

    def forward(self, image, speed):
        features = F.relu(self.image_fc(self.backbone(image)))
        joined = self.join(torch.cat([features, self.speed_in(speed)], 1))
        controls = torch.stack([b(joined) for b in self.branches], 1)  # [B, 4, 3]
        return controls, self.speed_head(features)


LOSS_WEIGHTS = torch.tensor([[0.5, 0.45, 0.05]])


def cilrs_loss(controls, pred_speed, branch, target, speed):
    chosen = controls.gather(1, branch.view(-1, 1, 1).expand(controls.size(0), 1, 3)).squeeze(1)
    control_loss = ((chosen - target).abs() * LOSS_WEIGHTS).sum(1).mean()
    speed_loss = (pred_speed - speed).abs().mean()
    return 0.95 * control_loss + 0.05 * speed_loss


COMMAND_BRANCH = torch.tensor([0, 0, 0, 1, 2, 3] + [0] * 250, dtype=torch.int64)


class Data:
    def __init__(self, path):
        with open(path, 'rb') as f:
            raw = f.read()
        if raw[:8] != b'VABSRAW1':
            sys.exit(f'{path}: not a vabs raw dataset (bad magic)')
        n_train, n_val, w, h, k = np.frombuffer(raw, np.int32, 5, 8)
        n = int(n_train + n_val)
        off = 28
        self.labels = torch.from_numpy(
            np.frombuffer(raw, np.uint8, n * h * w, off).reshape(n, h, w).copy())
        off += n * h * w
        self.speed = torch.from_numpy(np.frombuffer(raw, np.float32, n, off).copy())
        off += 4 * n
        self.command = torch.from_numpy(np.frombuffer(raw, np.uint8, n, off).astype(np.int64))
        off += n
        self.controls = torch.from_numpy(
            np.frombuffer(raw, np.float32, 3 * n, off).reshape(n, 3).copy())
        self.n_train, self.n_val = int(n_train), int(n_val)
        self.width, self.height, self.classes = int(w), int(h), int(k)
        self.class_ids = torch.arange(self.classes, dtype=torch.uint8)

    def batch(self, idx):
        """One-hot [B, K, H, W] with channels-last strides, speed, branch, controls."""
        onehot = (self.labels[idx].unsqueeze(-1) == self.class_ids).float()  # [B, H, W, K]
        speed = (self.speed[idx] / SPEED_NORM).unsqueeze(1)
        return (onehot.permute(0, 3, 1, 2), speed, COMMAND_BRANCH[self.command[idx]],
                self.controls[idx])


def validation_loss(net, data, first, count, max_samples=600):
    if count == 0:
        return 0.0
    net.eval()
    n = min(count, max_samples)
    idx = torch.tensor([first + i * count // n for i in range(n)], dtype=torch.int64)
    total = 0.0
    with torch.no_grad():
        for start in range(0, n, 60):
            image, speed, branch, target = data.batch(idx[start:start + 60])
            controls, pred_speed = net(image, speed)
            total += cilrs_loss(controls, pred_speed, branch, target, speed).item() * len(branch)
    net.train()
    return total / n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--data', required=True, help='raw dataset written by vabs bench train')
    ap.add_argument('--iterations', type=int, default=20)
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--batch', type=int, default=120)
    ap.add_argument('--lr', type=float, default=2e-4)
    ap.add_argument('--seed', type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    data = Data(args.data)
    if data.n_train < args.batch:
        sys.exit(f'{args.data}: {data.n_train} training samples, fewer than one batch')

    net = CilrsNet(data.classes, data.width, data.height).to(memory_format=torch.channels_last)
    net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=args.lr)
    # Validation on the held-out samples, or on the training samples when there are none.
    val_first, val_count = (data.n_train, data.n_val) if data.n_val > 0 else (0, data.n_train)
    eval_every = max(25, args.iterations // 20)
    lr, best_val, bad_evals = args.lr, 1e30, 0
    ckpt = os.path.join(tempfile.gettempdir(), f'train_cilrs_{os.getpid()}.pt')
    gen = torch.Generator().manual_seed(args.seed)

    start, cpu_start = time.perf_counter(), time.process_time()
    last_ckpt = start
    for it in range(args.iterations):
        idx = torch.randint(0, data.n_train, (args.batch,), generator=gen)
        optimizer.zero_grad()
        batch_loss = 0.0
        for first in range(0, args.batch, MICRO_BATCH):
            n = min(MICRO_BATCH, args.batch - first)
            image, speed, branch, target = data.batch(idx[first:first + n])
            controls, pred_speed = net(image, speed)
            loss = cilrs_loss(controls, pred_speed, branch, target, speed) * (n / args.batch)
            loss.backward()
            batch_loss += loss.item()
        if not np.isfinite(batch_loss):
            sys.exit(f'diverged at iteration {it}')
        optimizer.step()
        if (it + 1) % eval_every == 0 or it + 1 == args.iterations:
            val = validation_loss(net, data, val_first, val_count)
            if val < best_val * 0.999:
                best_val, bad_evals = val, 0
            else:
                bad_evals += 1
                if bad_evals >= 5:
                    lr, bad_evals = lr * 0.1, 0
                    for g in optimizer.param_groups:
                        g['lr'] = lr
        if time.perf_counter() - last_ckpt > 60 and it + 1 < args.iterations:
            torch.save({'model': net.state_dict(), 'optimizer': optimizer.state_dict()}, ckpt)
            last_ckpt = time.perf_counter()
    train_s = time.perf_counter() - start
    cpu_s = time.process_time() - cpu_start
    if os.path.exists(ckpt):
        os.remove(ckpt)
    print(json.dumps({'samples_per_s': args.iterations * args.batch / train_s,
                      'train_s': train_s, 'cpu_s': cpu_s, 'iterations': args.iterations, 'batch': args.batch,
                      'threads': torch.get_num_threads(), 'final_loss': batch_loss,
                      'torch': torch.__version__}))


if __name__ == '__main__':
    main()
