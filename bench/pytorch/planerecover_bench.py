"""PlaneRecover's network and loss in PyTorch (CPU or CUDA), timed the same way as
`planeforge train --bench`: random 192x320 inputs, Adam(1e-4, betas 0.99/0.9999), fp32, one JSON
line out (the best of --repeat timings of --steps steps each).

The layer table is spec planerecover.md section 2 (12,743,015 parameters at width 1); padding and
upsampling match crates/net/src/model.rs so both sides do the same arithmetic.
"""
import argparse
import json
import os
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

M = 5          # planes
K = M + 1      # segmentation channels


def conv(cin, cout, k, s):
    layer = nn.Conv2d(cin, cout, k, stride=s, padding=k // 2)
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def deconv(cin, cout):
    layer = nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1)
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class PlaneNet(nn.Module):
    def __init__(self, width=1.0):
        super().__init__()
        c = lambda n: max(2, int(round(n * width)))
        self.cnv1, self.cnv1b = conv(3, c(32), 7, 2), conv(c(32), c(32), 7, 1)
        self.cnv2, self.cnv2b = conv(c(32), c(64), 5, 2), conv(c(64), c(64), 5, 1)
        self.cnv3, self.cnv3b = conv(c(64), c(128), 3, 2), conv(c(128), c(128), 3, 1)
        self.cnv4, self.cnv4b = conv(c(128), c(256), 3, 2), conv(c(256), c(256), 3, 1)
        self.cnv5, self.cnv5b = conv(c(256), c(512), 3, 2), conv(c(512), c(512), 3, 1)
        self.cnv6_plane, self.cnv7_plane = conv(c(512), c(512), 3, 2), conv(c(512), c(512), 3, 2)
        self.param = conv(c(512), 3 * M, 1, 1)
        self.upcnv5, self.icnv5 = deconv(c(512), c(256)), conv(2 * c(256), c(256), 3, 1)
        self.upcnv4, self.icnv4 = deconv(c(256), c(128)), conv(2 * c(128), c(128), 3, 1)
        self.disp4 = conv(c(128), K, 3, 1)
        self.upcnv3, self.icnv3 = deconv(c(128), c(64)), conv(2 * c(64) + K, c(64), 3, 1)
        self.disp3 = conv(c(64), K, 3, 1)
        self.upcnv2, self.icnv2 = deconv(c(64), c(32)), conv(2 * c(32) + K, c(32), 3, 1)
        self.disp2 = conv(c(32), K, 3, 1)
        self.upcnv1, self.icnv1 = deconv(c(32), c(16)), conv(c(16) + K, c(16), 3, 1)
        self.disp1 = conv(c(16), K, 3, 1)

    def forward(self, x):
        r = F.relu
        up = lambda t: F.interpolate(t, scale_factor=2, mode="bilinear", align_corners=False)
        c1 = r(self.cnv1b(r(self.cnv1(x))))
        c2 = r(self.cnv2b(r(self.cnv2(c1))))
        c3 = r(self.cnv3b(r(self.cnv3(c2))))
        c4 = r(self.cnv4b(r(self.cnv4(c3))))
        c5 = r(self.cnv5b(r(self.cnv5(c4))))
        p = self.param(r(self.cnv7_plane(r(self.cnv6_plane(c5)))))
        planes = p.mean(dim=(2, 3)).reshape(-1, M, 3) * 0.01
        i5 = r(self.icnv5(torch.cat([r(self.upcnv5(c5)), c4], 1)))
        i4 = r(self.icnv4(torch.cat([r(self.upcnv4(i5)), c3], 1)))
        d4 = self.disp4(i4)
        i3 = r(self.icnv3(torch.cat([r(self.upcnv3(i4)), c2, up(d4)], 1)))
        d3 = self.disp3(i3)
        i2 = r(self.icnv2(torch.cat([r(self.upcnv2(i3)), c1, up(d3)], 1)))
        d2 = self.disp2(i2)
        i1 = r(self.icnv1(torch.cat([r(self.upcnv1(i2)), up(d2)], 1)))
        d1 = self.disp1(i1)
        return planes, [d1, d2, d3, d4]


def rays(k, h, w, scale, device):
    fx, fy, cx, cy = (v / scale for v in k)
    ar = lambda n: torch.arange(n, dtype=torch.float32, device=device)
    ys, xs = torch.meshgrid(ar(h), ar(w), indexing="ij")
    return torch.stack([(xs - cx) / fx, (ys - cy) / fy, torch.ones_like(xs)]).reshape(1, 3, h * w)


def plane_loss(planes, logits, depth, label, k, alpha=0.1):
    total = 0.0
    for s, lg in enumerate(logits):
        f = 2 ** s
        b, _, h, w = lg.shape
        d = F.avg_pool2d(depth, f) if f > 1 else depth
        y = F.avg_pool2d(label, f) if f > 1 else label
        q = rays(k, h, w, f, depth.device) * d.reshape(b, 1, h * w)
        resid = (torch.bmm(planes, q).reshape(b, M, h, w) - 1).abs()
        prob = torch.softmax(lg, 1)
        depth_term = (prob[:, :M] * resid).sum(1).mean()
        lse = torch.logsumexp(lg, 1, keepdim=True)
        log_plane = torch.logsumexp(lg[:, :M], 1, keepdim=True) - lse
        log_non = lg[:, M:] - lse
        ce = (-y * log_plane - (1 - y) * log_non).mean()
        total = total + depth_term + alpha * ce
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--width-factor", type=float, default=1.0)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="timings of --steps steps; the best is reported")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(1)
    dev = torch.device(a.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    net = PlaneNet(a.width_factor).to(dev)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.99, 0.9999), eps=1e-8)
    b, h, w = a.batch, a.height, a.width
    image = (torch.rand(b, 3, h, w) * 2 - 1).to(dev)
    depth = (torch.rand(b, 1, h, w) * 28 + 2).to(dev)
    label = (torch.rand(b, 1, h, w) < 0.7).float().to(dev)
    k = (w * 0.5, w * 0.5, w * 0.5, h * 0.5)

    def step():
        opt.zero_grad(set_to_none=True)
        planes, logits = net(image)
        loss = plane_loss(planes, logits, depth, label, k)
        loss.backward()
        opt.step()

    for _ in range(a.warmup):
        step()
    sync()
    times, cpu = [], []
    for _ in range(max(1, a.repeat)):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(a.steps):
            step()
        sync()
        times.append(time.perf_counter() - t0)
        cpu.append((time.process_time() - c0) / a.steps)
    best = min(times)
    sps = a.steps * b / best
    out = {
        "bench": "train_step", "impl": "pytorch", "torch": torch.__version__, "device": a.device,
        "threads": a.threads, "width_factor": a.width_factor,
        "params": sum(p.numel() for p in net.parameters()), "input": [b, 3, h, w], "steps": a.steps,
        "repeat": len(times), "samples_per_s": sps, "s_per_step": b / sps,
        "all_samples_per_s": [a.steps * b / t for t in times],
        # CPU seconds of the whole process (every thread) per step, the fewest over the timings.
        "cpu_s_per_step": min(cpu),
    }
    if dev.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(dev)
        out["cudnn_tf32"] = torch.backends.cudnn.allow_tf32
        out["matmul_tf32"] = torch.backends.cuda.matmul.allow_tf32
    print(json.dumps(out))


if __name__ == "__main__":
    main()
