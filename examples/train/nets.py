"""The studies' networks, as ../shared/NETWORKS.md specifies them (docs/models.md).

Steering (Tables I–III of the steering-fusion study): one trunk per modality of four blocks
[conv 3×3 "same" → ReLU → conv 3×3 "same" → ReLU → max-pool 2×2 stride 2, rounding up], then
NetEmb (per-modality 512 embeddings, concatenated), NetConEmb (the flattened maps concatenated)
or NetGated (a gating network weighs the two embeddings). No layer has a bias term.

`width` scales the trunk's kernel counts (16, 32, 48, 64 at width 1). The shipped models use
width 0.25 (4, 8, 12, 16 kernels) so that they train on a CPU in minutes: the flattened maps
shrink by the same factor (camera 1280, LiDAR 912 instead of 5120 and 3648); every fully
connected layer after them keeps the study's size.

The LiDAR input is ugvdata's 1×16×900 (rings × azimuth columns), the transpose of the study's
900×16; pooling rounds up the same way, so the map is 16 × 1 × 57 here against 57 × 1 × 16.

The scene classifier is not the study's VGG16 (pre-trained weights cannot be downloaded here):
a small CNN trained from scratch on simulated frames, said so in its model card.
"""
import torch
from torch import nn

KERNELS = (16, 32, 48, 64)


def trunk(in_ch, width):
    """Layers 1–20: four conv-conv-pool blocks; pools round up (ceil_mode) as the study's sizes say."""
    layers, c = [], in_ch
    for k in KERNELS:
        k = max(1, round(k * width))
        layers += [nn.Conv2d(c, k, 3, padding=1, bias=False), nn.ReLU(),
                   nn.Conv2d(k, k, 3, padding=1, bias=False), nn.ReLU(),
                   nn.MaxPool2d(2, 2, ceil_mode=True)]
        c = k
    return nn.Sequential(*layers, nn.Flatten())


def flat_size(t, shape):
    with torch.no_grad():
        return t(torch.zeros(1, *shape)).shape[1]


def fc(i, o, relu=True):
    return [nn.Linear(i, o, bias=False)] + ([nn.ReLU()] if relu else [])


class Steering(nn.Module):
    """Common inputs: rgb N×3×120×160 and range N×1×16×900, normalised; output N×1, steering / 100."""

    rgb_shape = (3, 120, 160)
    range_shape = (1, 16, 900)

    def __init__(self, width):
        super().__init__()
        self.cam = trunk(3, width)
        self.lidar = trunk(1, width)
        self.cam_flat = flat_size(self.cam, self.rgb_shape)
        self.lidar_flat = flat_size(self.lidar, self.range_shape)


class NetEmb(Steering):
    """Table I: per-modality FC → 512 embeddings, concatenated (1024) → 32 → 10 → 1."""

    def __init__(self, width=1.0):
        super().__init__(width)
        self.cam_emb = nn.Sequential(*fc(self.cam_flat, 512))
        self.lidar_emb = nn.Sequential(*fc(self.lidar_flat, 512))
        self.head = nn.Sequential(*fc(1024, 32), *fc(32, 10), *fc(10, 1, relu=False))

    def forward(self, rgb, rng):
        e = torch.cat([self.cam_emb(self.cam(rgb)), self.lidar_emb(self.lidar(rng))], dim=1)
        return self.head(e)


class NetConEmb(Steering):
    """Table II: the flattened maps concatenated → 1024 → 32 → 10 → 1 (no per-modality embedding)."""

    def __init__(self, width=1.0):
        super().__init__(width)
        self.head = nn.Sequential(*fc(self.cam_flat + self.lidar_flat, 1024), *fc(1024, 32),
                                  *fc(32, 10), *fc(10, 1, relu=False))

    def forward(self, rgb, rng):
        return self.head(torch.cat([self.cam(rgb), self.lidar(rng)], dim=1))


class NetGated(Steering):
    """Table III: embeddings as NetEmb; a gate FC 1024 → 64 → 2 gives one weight per modality
    (unnormalised, as the study states none); fused = w_cam·e_cam + w_lidar·e_lidar → 32 → 1."""

    def __init__(self, width=1.0):
        super().__init__(width)
        self.cam_emb = nn.Sequential(*fc(self.cam_flat, 512))
        self.lidar_emb = nn.Sequential(*fc(self.lidar_flat, 512))
        self.gate = nn.Sequential(*fc(1024, 64), *fc(64, 2, relu=False))
        self.head = nn.Sequential(*fc(512, 32), *fc(32, 1, relu=False))

    def forward(self, rgb, rng):
        ec = self.cam_emb(self.cam(rgb))
        el = self.lidar_emb(self.lidar(rng))
        w = self.gate(torch.cat([ec, el], dim=1))
        return self.head(w[:, 0:1] * ec + w[:, 1:2] * el)


STEERING_NETS = {"NetEmb": NetEmb, "NetConEmb": NetConEmb, "NetGated": NetGated}


class SceneNet(nn.Module):
    """Scene classifier, N×3×224×224 normalised → N×3 class probabilities (softmax in the graph).
    A stride-2 first convolution (224 → 112, cheap enough for CPU training), then four
    conv-BN-ReLU-pool blocks (16, 32, 48, 64), global average pool, FC → 3."""

    def __init__(self, classes=3):
        super().__init__()
        layers = [nn.Conv2d(3, 16, 3, stride=2, padding=1), nn.BatchNorm2d(16), nn.ReLU()]
        c = 16
        for k in (16, 32, 48, 64):
            layers += [nn.Conv2d(c, k, 3, padding=1), nn.BatchNorm2d(k), nn.ReLU(), nn.MaxPool2d(2, 2)]
            c = k
        self.features = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.fc = nn.Linear(c, classes)

    def logits(self, x):
        return self.fc(self.features(x))

    def forward(self, x):
        return torch.softmax(self.logits(x), dim=1)
