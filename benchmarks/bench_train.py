"""Benchmark of fine-tuning on this machine (run: `make bench`; the GPU check: `make bench-gpu`).

Prints (1) the augmentation gather's throughput: SDIs inflated per second by `to_images` on a
batch of 100 at 32^2, 64^2 and 224^2 (median of 20); (2) training images per second of
VGG16-FDC, one SGD step (forward, backward, update) on a batch, at each profile's width and
image size (median of 5 steps after 2 warm-up steps). Threads: torch's default (one per core)
unless --threads. All numbers of one run come from one process, so ratios between them hold.

(3) The GPU check, on a CUDA device only (`--gpu`: this part alone): the paper profile's net,
image size, batch and SGD recipe, a training step as finetune takes it (the gather from raw
SDIs on the device, forward, loss, backward, update) and a scoring pass at the evaluation
batch, at fp32 and bf16-mixed (autocast, as Lightning's precision) with channels_last off and
on; images per second (median of 10 steps after 3), and the paper-profile epoch projected
from them: one fold's training part of the paper's 111,965 SDIs, then its validation and test
parts scored. Torch's defaults otherwise (cudnn.benchmark off, TF32 convolutions), as the
Trainer leaves them. Without CUDA it says so and exits 0.

`--quick`: the same lines at the smallest size (the gather at 32^2, the smoke net alone, 2 timed
steps or passes after 1), to check that the benchmark runs; its numbers are noisier.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from collections.abc import Callable
from typing import NamedTuple

import torch

from aerofdc.config import Config, compose, validate
from aerofdc.data.augment import index_map, to_images
from aerofdc.nets.model import build_vgg16_fdc, count_parameters

PAPER_SDIS = 111_965  # the paper's data set; the paper profile makes about as many


class Budget(NamedTuple):
    """How much each part measures: (timed, warm-up) repeats of the gather, the CPU training
    step and the GPU check, and the gather's image sizes."""

    gather: tuple[int, int]
    training: tuple[int, int]
    gpu: tuple[int, int]
    gather_sizes: tuple[int, ...]


FULL = Budget(gather=(20, 3), training=(5, 2), gpu=(10, 3), gather_sizes=(32, 64, 224))
QUICK = Budget(gather=(2, 1), training=(2, 1), gpu=(2, 1), gather_sizes=(32,))


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def bench_gather(device: torch.device, budget: Budget) -> None:
    sdi = torch.rand(100, 15, 31, device=device)
    repeats, warmup = budget.gather
    print(f"gather (to_images, batch 100, {device}): SDIs per second, median of {repeats}")
    for size in budget.gather_sizes:
        index = torch.from_numpy(index_map("all_repeat", size)).to(device)

        def gather(index: torch.Tensor = index) -> torch.Tensor:
            return to_images(sdi, index, 0.449, 0.226)

        s = median_seconds(gather, repeats, warmup)
        print(f"  {size:3d}x{size:<3d} {100 / s:12,.0f} SDIs/s")


def bench_training(
    device: torch.device, cases: list[tuple[str, str, float, int, int]], budget: Budget
) -> None:
    repeats, warmup = budget.training
    print(
        f"training (one SGD step, fp32, {device}, {torch.get_num_threads()} threads): images per "
        f"second, median of {repeats}"
    )
    for name, arch, width, size, batch in cases:
        model = build_vgg16_fdc(width=width, arch=arch).to(device)
        opt = torch.optim.SGD(model.parameters(), lr=1e-4, momentum=0.9)
        x = torch.randn(batch, 1, size, size, device=device)
        y = torch.randint(0, 10, (batch,), device=device)

        def step(
            model: torch.nn.Module = model,
            opt: torch.optim.Optimizer = opt,
            x: torch.Tensor = x,
            y: torch.Tensor = y,
        ) -> None:
            opt.zero_grad()
            torch.nn.functional.cross_entropy(model(x), y).backward()
            opt.step()
            if device.type == "cuda":
                torch.cuda.synchronize()

        s = median_seconds(step, repeats, warmup)
        print(
            f"  {name:6s} {arch:8s} width {width:<6} {size:3d}x{size:<3d} batch {batch:3d} "
            f"({count_parameters(model):>11,} parameters) {batch / s:8.1f} images/s"
        )


def bench_gpu(device: torch.device, cfg: Config, budget: Budget) -> None:
    """The GPU check (module docstring, part 3) of the profile composed in `cfg`."""
    t, size, cv, scoring = cfg.train, cfg.augment.image_size, cfg.cv, cfg.runtime.eval_batch_size
    train_part = PAPER_SDIS * (1 - 1 / cv.n_folds) * (1 - cv.val_fraction)
    scored = PAPER_SDIS - train_part  # the fold's validation and test parts
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else str(device)
    print(
        f"GPU check ({name}, torch {torch.__version__}): the {cfg.profile} profile's "
        f"{cfg.model.arch} at width {cfg.model.width}, {size}x{size}, batch {t.batch_size} "
        f"(scoring {scoring}); paper epoch = {train_part:,.0f} training images + "
        f"{scored:,.0f} scored (one fold of {PAPER_SDIS:,} SDIs), {t.epochs} epochs a fold"
    )
    index = torch.from_numpy(index_map("all_tile", size)).to(device)
    sdi = torch.rand(t.batch_size, 15, 31, device=device)
    labels = torch.randint(0, 10, (t.batch_size,), device=device)
    eval_sdi = torch.rand(scoring, 15, 31, device=device)
    for precision in ("32-true", "bf16-mixed"):
        for channels_last in (False, True):
            model = build_vgg16_fdc(width=cfg.model.width, arch=cfg.model.arch).to(device)
            opt = torch.optim.SGD(model.parameters(), lr=t.lr, momentum=t.momentum)

            def autocast(precision: str = precision) -> contextlib.AbstractContextManager:
                on = precision == "bf16-mixed"
                return torch.autocast(device.type, dtype=torch.bfloat16, enabled=on)

            def images(batch: torch.Tensor, channels_last: bool = channels_last) -> torch.Tensor:
                x = to_images(batch, index, cfg.model.mean, cfg.model.std)  # as FdcModule
                return x.contiguous(memory_format=torch.channels_last) if channels_last else x

            def sync() -> None:
                if device.type == "cuda":
                    torch.cuda.synchronize(device)

            def step(
                model: torch.nn.Module = model,
                opt: torch.optim.Optimizer = opt,
                autocast: Callable[[], contextlib.AbstractContextManager] = autocast,
                images: Callable[[torch.Tensor], torch.Tensor] = images,
            ) -> None:
                opt.zero_grad()
                with autocast():
                    loss = torch.nn.functional.cross_entropy(model(images(sdi)), labels)
                loss.backward()
                opt.step()
                sync()

            def score(
                model: torch.nn.Module = model,
                autocast: Callable[[], contextlib.AbstractContextManager] = autocast,
                images: Callable[[torch.Tensor], torch.Tensor] = images,
            ) -> None:
                with torch.inference_mode(), autocast():
                    model(images(eval_sdi))
                sync()

            model.train()
            train_rate = t.batch_size / median_seconds(step, *budget.gpu)
            model.eval()
            score_rate = scoring / median_seconds(score, *budget.gpu)
            epoch_s = train_part / train_rate + scored / score_rate
            print(
                f"  {precision:10s} channels_last {'on ' if channels_last else 'off'}  "
                f"train {train_rate:8,.0f} images/s  score {score_rate:8,.0f} images/s  "
                f"paper epoch {epoch_s / 60:6.1f} min, fold {epoch_s * t.epochs / 3600:6.2f} h"
            )
            del model, opt
            if device.type == "cuda":
                torch.cuda.empty_cache()
    print(
        "  (the paper profile trains with precision auto = bf16-mixed where the GPU has bf16 "
        "units, channels_last on)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0: torch's default)"
    )
    parser.add_argument(
        "--full", action="store_true", help="also the paper's full-width net at 224^2 (slow on CPU)"
    )
    parser.add_argument("--gpu", action="store_true", help="the GPU check alone")
    parser.add_argument("--quick", action="store_true", help="the smallest size (a check)")
    args = parser.parse_args()
    budget = QUICK if args.quick else FULL
    if args.threads:
        torch.set_num_threads(args.threads)
    cuda = torch.cuda.is_available()
    if not cuda:
        print("no CUDA device here: the GPU check (bf16, channels_last, paper epoch) does not run")
        if args.gpu:
            return
    device = torch.device("cuda" if cuda else "cpu")
    if args.gpu:
        bench_gpu(device, validate(compose("paper")), budget)
        return
    bench_gather(device, budget)
    # the smoke profile's net as it composes; the cpu profile's net at its batch and at the old
    # batch 32, without and with batch norm, then at twice the width and image size: what each
    # costs per image
    smoke = validate(compose("smoke"))
    cases = [
        (
            "smoke",
            smoke.model.arch,
            smoke.model.width,
            smoke.augment.image_size,
            smoke.train.batch_size,
        ),
        ("old", "vgg16", 0.125, 32, 32),
        ("cpu", "vgg16", 0.125, 32, 128),
        ("cpu", "vgg16_bn", 0.125, 32, 32),
        ("cpu", "vgg16_bn", 0.125, 32, 128),
        ("cpu", "vgg16_bn", 0.25, 32, 128),
        ("cpu", "vgg16_bn", 0.125, 64, 128),
    ]
    if args.quick:
        cases = cases[:1]
    elif args.full or device.type == "cuda":
        cases.append(("paper", "vgg16", 1.0, 224, 8 if device.type == "cpu" else 100))
    bench_training(device, cases, budget)
    if cuda:
        bench_gpu(device, validate(compose("paper")), budget)


if __name__ == "__main__":
    main()
