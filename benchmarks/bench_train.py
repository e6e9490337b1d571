"""Benchmark of fine-tuning on this machine (run: `make bench`).

Prints (1) the augmentation gather's throughput: SDIs inflated per second by `to_images` on a
batch of 100 at 32^2, 64^2 and 224^2 (median of 20); (2) training images per second of
VGG16-FDC, one SGD step (forward, backward, update) on a batch, at each profile's width and
image size (median of 5 steps after 2 warm-up steps). Threads: torch's default (one per core)
unless --threads. All numbers of one run come from one process, so ratios between them hold.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from aerofdc.data.augment import index_map, to_images
from aerofdc.nets.model import build_vgg16_fdc, count_parameters


def median_seconds(fn, repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def bench_gather(device: torch.device) -> None:
    sdi = torch.rand(100, 15, 31, device=device)
    print(f"gather (to_images, batch 100, {device}): SDIs per second, median of 20")
    for size in (32, 64, 224):
        index = torch.from_numpy(index_map("all_repeat", size)).to(device)
        s = median_seconds(lambda index=index: to_images(sdi, index, 0.449, 0.226), 20, 3)
        print(f"  {size:3d}x{size:<3d} {100 / s:12,.0f} SDIs/s")


def bench_training(device: torch.device, cases: list[tuple[str, str, float, int, int]]) -> None:
    print(
        f"training (one SGD step, fp32, {device}, {torch.get_num_threads()} threads): images per "
        "second, median of 5"
    )
    for name, arch, width, size, batch in cases:
        model = build_vgg16_fdc(width=width, arch=arch).to(device)
        opt = torch.optim.SGD(model.parameters(), lr=1e-4, momentum=0.9)
        x = torch.randn(batch, 1, size, size, device=device)
        y = torch.randint(0, 10, (batch,), device=device)

        def step(model=model, opt=opt, x=x, y=y) -> None:
            opt.zero_grad()
            torch.nn.functional.cross_entropy(model(x), y).backward()
            opt.step()
            if device.type == "cuda":
                torch.cuda.synchronize()

        s = median_seconds(step, 5, 2)
        print(
            f"  {name:6s} {arch:8s} width {width:<6} {size:3d}x{size:<3d} batch {batch:3d} "
            f"({count_parameters(model):>11,} parameters) {batch / s:8.1f} images/s"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0: torch's default)"
    )
    parser.add_argument(
        "--full", action="store_true", help="also the paper's full-width net at 224^2 (slow on CPU)"
    )
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    bench_gather(device)
    # the cpu profile's net at its batch and at the old batch 32, without and with batch norm,
    # then at twice the width and image size: what each costs per image
    cases = [
        ("smoke", "vgg16_bn", 0.0625, 32, 32),
        ("old", "vgg16", 0.125, 32, 32),
        ("cpu", "vgg16", 0.125, 32, 128),
        ("cpu", "vgg16_bn", 0.125, 32, 32),
        ("cpu", "vgg16_bn", 0.125, 32, 128),
        ("cpu", "vgg16_bn", 0.25, 32, 128),
        ("cpu", "vgg16_bn", 0.125, 64, 128),
    ]
    if args.full or device.type == "cuda":
        cases.append(("paper", "vgg16", 1.0, 224, 8 if device.type == "cpu" else 100))
    bench_training(device, cases)


if __name__ == "__main__":
    main()
