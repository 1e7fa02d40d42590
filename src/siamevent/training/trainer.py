"""The training loop: SGD on balanced logistic loss over (template, search) pairs.

Run directory layout::

    config.json        the ExperimentConfig (beside every checkpoint)
    last.pt            resume checkpoint (model, optimizer, step, RNG), rewritten atomically
    model.pt           final weights + config, for ``load_model`` / the tracker
    best.pt            (with validation) the weights of the best validation success so far
    val/step_NNNNNNN.pt  (with ``train.keep_val_checkpoints``) the weights of every validated
                       step, for choosing a stopping point afterwards by another measure
    train_log.jsonl    one line per step: epoch, step, loss, lr, time (+ val_success,
                       val_sequences, val_seconds on the steps that validated; with
                       train.val_protocol=tre, val_success is TRE's and val_ope_success OPE's)

Resume is exact: pairs depend only on ``(seed, epoch, index)``, the learning
rate only on the epoch, and the checkpoint holds the model, the momentum
buffers and the torch RNG, so a run killed after any checkpoint and resumed
logs the same losses and ends with the same weights as one that never stopped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from siamevent.errors import CheckpointError, ConfigError, Terminated, TrainingDivergedError, TrainingError
from siamevent.io_utils import (
    atomic_write_text,
    exclusive_lock,
    missing_folders,
    remove_stale_temporaries,
    remove_what_was_made,
)
from siamevent.models.checkpoint import config_differences, load_weights
from siamevent.training.checkpoint import read_checkpoint, save_checkpoint
from siamevent.training.config import ExperimentConfig
from siamevent.training.distributed import (
    DistributedContext,
    barrier,
    init_distributed,
    mean_across_processes,
    shutdown,
)
from siamevent.training.losses import (
    balanced_logistic_loss,
    feature_distillation_loss,
    response_distillation_loss,
    scale_head_loss,
)
from siamevent.training.pairs import PairDataset, collate_pairs, derive_seed

LOG_FILE = "train_log.jsonl"
RESUME_FILE = "last.pt"
FINAL_FILE = "model.pt"
BEST_FILE = "best.pt"
#: held in --out while a run writes there, so a second run into it fails at once
LOCK_FILE = ".siamevent-train.lock"
VAL_CHECKPOINT_DIR = "val"
#: train-config fields a resumed run may change without breaking exactness
RESUMABLE_CHANGES = ("epochs", "checkpoint_every_steps", "num_workers", "num_threads", "device", "amp",
                     "val_dir", "val_split", "val_every_steps", "val_tracker", "val_tracker_set",
                     "keep_val_checkpoints")


class PairForward(nn.Module):
    """Embedding + Siamese forward in one module, so DDP sees every parameter used.

    With a ``teacher`` (a frozen frames network, for distillation) it returns the
    responses and the distillation terms of the pair's frame crops by their log names:
    ``"distill"`` (``train.distill_target``) and, with a ``feature_weight``, ``"distill_features"``;
    a network with a scale head adds its term, ``"scale"``.
    """

    def __init__(self, net, teacher=None, train_template_backbone: bool = False, distill_target: str = "features",
                 feature_weight: float = 0.0, fixed_statistics: tuple[str, ...] = ()):
        super().__init__()
        self.net = net
        self.fixed_statistics = fixed_statistics
        self.teacher = teacher
        self.distill_target = distill_target
        self.feature_weight = feature_weight
        if teacher is not None:
            teacher.requires_grad_(False)
        self.frozen_template = net.template_backbone is not None and not train_template_backbone
        if self.frozen_template:
            net.template_backbone.requires_grad_(False)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.teacher is not None:
            self.teacher.eval()  # its BatchNorm statistics stay those it was trained with
        if self.frozen_template:
            self.net.template_backbone.eval()  # and so do a frozen frames template branch's
        for name in self.fixed_statistics:  # and those of train.frozen_layers with train.frozen_statistics
            self.net.get_submodule(name).eval()
        return self

    def forward(self, batch: dict):
        net = self.net
        config = net.config
        device = next(net.parameters()).device
        if isinstance(batch["template"], torch.Tensor):  # frames, or a frames template
            z = batch["template"].to(device)
        else:
            z = net.embed_crops(batch["template"], config.exemplar_size, batch["template_windows"])
        if isinstance(batch["search"], torch.Tensor):
            x = batch["search"].to(device)
        else:
            x = net.embed_crops(batch["search"], config.instance_size, batch["search_windows"])
        flips = batch.get("flips"), batch.get("vertical_flips")
        z, x = _mirrored(z, *flips), _mirrored(x, *flips)
        if self.teacher is None and net.scale_head is None:
            return net(z, x)
        zf, xf = net.template_features(z), net.features(x)
        responses = net.correlate(zf, xf)
        terms = {}
        if net.scale_head is not None:
            terms["scale"] = scale_head_loss(net.scale_maps(zf, xf), batch["size_log_changes"], batch.get("negatives"))
        if self.teacher is None:
            return responses, terms
        device = zf.device
        with torch.no_grad():
            teacher_z = self.teacher.features(_mirrored(batch["template_image"].to(device), *flips))
            teacher_x = self.teacher.features(_mirrored(batch["search_image"].to(device), *flips))

        def features_term() -> torch.Tensor:
            return 0.5 * (feature_distillation_loss(zf, teacher_z) + feature_distillation_loss(xf, teacher_x))

        if self.distill_target == "features":
            terms["distill"] = features_term()
            return responses, terms
        with torch.no_grad():
            teacher_responses = self.teacher.correlate(teacher_z, teacher_x)
        terms["distill"] = response_distillation_loss(responses, teacher_responses)
        if self.feature_weight:
            terms["distill_features"] = features_term()
        return responses, terms


def _freeze(net: nn.Module, names: tuple[str, ...]) -> None:
    """Take the parameters of the modules ``names`` (``train.frozen_layers``) out of training."""
    for name in names:
        try:
            module = net.get_submodule(name)
        except AttributeError:
            known = [n for n, m in net.named_modules() if n and any(True for _ in m.parameters())]
            raise ConfigError(f"train.frozen_layers: the network has no module {name!r}; "
                              f"modules with weights: {', '.join(known)}") from None
        module.requires_grad_(False)
    if names and not any(p.requires_grad for p in net.parameters()):
        raise ConfigError(f"train.frozen_layers={list(names)} freezes the whole network; nothing is left to train")


def _mirrored(crops: torch.Tensor, flips, vertical_flips=None) -> torch.Tensor:
    """``crops`` with the samples whose flag in ``flips`` is set mirrored left-right, and those
    whose flag in ``vertical_flips`` is set mirrored top-bottom."""
    for flags, axis in ((flips, -1), (vertical_flips, -2)):
        if flags and any(flags):
            mask = torch.tensor(flags, device=crops.device).view(-1, 1, 1, 1)
            crops = torch.where(mask, crops.flip(axis), crops)
    return crops


def load_teacher(config: ExperimentConfig, device) -> nn.Module | None:
    """The frozen frames network ``train.distill_from`` names, checked against the run's crops."""
    path = config.train.distill_from
    if path is None:
        return None
    from siamevent.training.checkpoint import load_model

    teacher, teacher_config = load_model(path, map_location=device)
    model = teacher_config.model
    if model.representation != "frames":
        raise ConfigError(f"train.distill_from={path}: a frames network is needed, this one takes "
                          f"{model.representation!r}")
    if config.model.representation == "frames":
        raise ConfigError("train.distill_from: the student must be an event network, not representation='frames'")
    # responses of any width align; features only at the student's width
    compares_features = config.train.distill_target == "features" or config.train.distill_feature_weight
    if (model.exemplar_size, model.instance_size) != (config.model.exemplar_size, config.model.instance_size) or (
            compares_features and model.width_mult != config.model.width_mult):
        raise ConfigError(
            f"train.distill_from={path}: its crops / width ({model.exemplar_size}/{model.instance_size}, "
            f"{model.width_mult}) differ from the run's ({config.model.exemplar_size}/"
            f"{config.model.instance_size}, {config.model.width_mult}); the features must align"
        )
    return teacher.to(device).eval()


class EpochBatches(torch.utils.data.Sampler):
    """Batches ``[(epoch, index), ...]`` of one process: step ``s`` of rank ``r`` takes indices
    ``(s * world + r) * batch_size + [0, batch_size)``, starting at ``start_step``."""

    def __init__(self, epoch: int, steps: int, batch_size: int, context: DistributedContext, start_step: int = 0):
        self.epoch, self.steps, self.batch_size = epoch, steps, batch_size
        self.rank, self.world = context.rank, context.world_size
        self.start_step = start_step

    def __iter__(self):
        for step in range(self.start_step, self.steps):
            base = (step * self.world + self.rank) * self.batch_size
            yield [(self.epoch, base + j) for j in range(self.batch_size)]

    def __len__(self) -> int:
        return self.steps - self.start_step


def steps_per_epoch(config: ExperimentConfig, world_size: int) -> int:
    steps = config.train.epoch_size // (config.train.batch_size * world_size)
    if steps < 1:
        raise ConfigError(
            f"TrainConfig.epoch_size={config.train.epoch_size} is smaller than one step "
            f"(batch_size {config.train.batch_size} x {world_size} processes); raise epoch_size"
        )
    return steps


def _check_resumable(stored: ExperimentConfig, current: ExperimentConfig, path: Path) -> None:
    differences = []
    if stored.model != current.model:
        a, b = stored.model.to_dict(), current.model.to_dict()
        differences += [f"model.{k}: {a[k]!r} -> {b[k]!r}" for k in a if a[k] != b[k]]
    a, b = stored.train.to_dict(), current.train.to_dict()
    differences += [f"train.{k}: {a[k]!r} -> {b[k]!r}" for k in a
                    if a[k] != b[k] and k not in RESUMABLE_CHANGES]
    if differences:
        raise CheckpointError(
            f"{path}: cannot resume with a different config ({'; '.join(differences)}); "
            f"only {list(RESUMABLE_CHANGES)} may change, or start a new --out directory"
        )


def _load_initial_weights(net: nn.Module, config: ExperimentConfig, path: str) -> None:
    """Fine-tuning start: the network weights of checkpoint ``path``, whose model config must match."""
    payload = read_checkpoint(path)
    differences = config_differences(payload["config"].model, config.model)
    if differences:
        raise CheckpointError(f"{path}: cannot initialise from it, model config differs: " + "; ".join(differences))
    load_weights(net, payload["model"], str(path))


#: a data-loader worker that delivers no batch for this long is taken as hung; an epoch's first
#: batch may have to read every training sequence first (about two minutes for the real set)
LOADER_TIMEOUT_S = 900.0


#: how long a broken connection to the data-loader worker waits for the worker to have ended
WORKER_END_WAIT_S = 10.0


@dataclasses.dataclass(frozen=True)
class WorkerDeath:
    """A data-loader worker's death: torch's words for it, and whether SIGTERM ended it."""

    text: str
    by_sigterm: bool


def _torch_worker_death_message(exc: BaseException) -> str | None:
    """torch's message when a data-loader worker died, if that is what ``exc`` or its causes are.

    torch raises it from its SIGCHLD handler in whatever the training process runs at that moment,
    so a reader's error wrapper (e.g. around an ``events.h5`` read) may carry it as its cause.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        text = str(exc)
        if isinstance(exc, RuntimeError) and "DataLoader worker" in text and (
                "killed by signal" in text or "exited unexpectedly" in text):
            return " ".join(text.split())
        exc = exc.__cause__ or exc.__context__
    return None


def _ended_workers(loader, wait_s: float) -> list[tuple[int, int]]:
    """``(pid, exit code)`` of the loader's workers that have ended, each waited for up to
    ``wait_s`` in all. The worker processes are torch's, private: read defensively."""
    workers = getattr(getattr(loader, "_iterator", None), "_workers", ())
    deadline = time.monotonic() + wait_s
    ended = []
    for worker in workers:
        with contextlib.suppress(Exception):
            worker.join(timeout=max(0.0, deadline - time.monotonic()))
        code = getattr(worker, "exitcode", None)
        if code:
            ended.append((worker.pid, code))
    return ended


def loader_worker_death(exc: BaseException, loader) -> WorkerDeath | None:
    """How a data-loader worker of ``loader`` died, if that is what ended the run with ``exc``.

    Which sign of it comes first is a race: torch's SIGCHLD handler names the signal, its queue
    finds the worker gone ("exited unexpectedly"), or the worker, dying while it hands over a
    batch, breaks the connection (``ConnectionResetError``, ``EOFError``) before it has ended.
    """
    text = _torch_worker_death_message(exc)
    if text is None and not isinstance(exc, (ConnectionError, EOFError)):
        return None
    ended = _ended_workers(loader, wait_s=0.0 if text else WORKER_END_WAIT_S)
    if text is None:
        if not ended:
            return None
        pid, code = ended[0]
        how = f"is killed by signal: {signal.strsignal(-code)}" if code < 0 else f"exited with code {code}"
        text = f"DataLoader worker (pid {pid}) {how}"
    by_sigterm = "killed by signal: Terminated" in text or any(code == -signal.SIGTERM for _, code in ended)
    return WorkerDeath(text, by_sigterm)


@contextlib.contextmanager
def _child_deaths_ignored(active: bool):
    """SIGCHLD handled by a no-op within, when ``active`` and in the main thread (where handlers are set)."""
    if not active or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    try:
        yield
    finally:
        signal.signal(signal.SIGCHLD, previous)


def _watched(loader, out_dir: Path):
    """The loader's batches; a worker that hangs past ``LOADER_TIMEOUT_S`` ends the run with a clear error."""
    iterator = iter(loader)
    while True:
        try:
            batch = next(iterator)
        except StopIteration:
            return
        except RuntimeError as exc:
            if "timed out" not in str(exc):
                raise
            raise TrainingError(
                f"{out_dir}: the data-loader worker delivered no batch in {LOADER_TIMEOUT_S:.0f} s (hung); "
                f"{RESUME_FILE} keeps the last checkpoint: rerun with --resume, or with "
                "--set train.num_workers=0 to load pairs in the training process"
            ) from None
        yield batch


TEMPLATE_BACKBONE = "template_backbone."


def _load_backbone(net: nn.Module, path: str) -> list[str]:
    """Copy every tensor of checkpoint ``path`` whose name and shape match ``net``'s; conv1 of
    another input width gets the checkpoint's filters averaged over their input channels,
    repeated on each of ``net``'s, so any input starts from the same spatial filters (negated
    on the OFF channel of a ``signed_polarity`` representation such as ``decay2``).
    Returns the names of the tensors left at their fresh initialisation."""
    payload = read_checkpoint(path)
    source = payload["model"]
    state = net.state_dict()
    signed = bool(getattr(net.representation, "signed_polarity", False))
    kept_fresh = []
    for name, tensor in state.items():
        if name.startswith(TEMPLATE_BACKBONE) and name not in source:
            # a frames template branch starts as the frames network's backbone, whole
            name = "backbone." + name.removeprefix(TEMPLATE_BACKBONE)
            if name in source and source[name].shape == tensor.shape:
                state[TEMPLATE_BACKBONE + name.removeprefix("backbone.")] = source[name].clone()
            else:
                kept_fresh.append(TEMPLATE_BACKBONE + name.removeprefix("backbone."))
            continue
        if name in source and source[name].shape == tensor.shape:
            state[name] = source[name].clone()
        elif (name in source and tensor.ndim == 4 and source[name].ndim == 4
              and source[name].shape[0] == tensor.shape[0] and source[name].shape[2:] == tensor.shape[2:]):
            mean_filter = source[name].mean(dim=1, keepdim=True)
            state[name] = mean_filter.expand_as(tensor).clone() / tensor.shape[1] * source[name].shape[1]
            if signed:  # [OFF, ON] of a signed image: the filters see ON - OFF as the frames network saw an image
                state[name][:, 0] *= -1.0
        else:
            kept_fresh.append(name)
    net.load_state_dict(state)
    return kept_fresh


def _truncate_log(path: Path, last_step: int) -> None:
    """Drop log lines written after the checkpoint a resumed run restarts from."""
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines()
            if line.strip() and json.loads(line)["step"] <= last_step]
    atomic_write_text(path, "".join(line + "\n" for line in kept))


def _trainer_state(epoch: int, step_in_epoch: int, global_step: int, elapsed: float,
                   best_val: float, best_step: int) -> dict:
    state = {
        "epoch": epoch,
        "step_in_epoch": step_in_epoch,
        "global_step": global_step,
        "elapsed_s": elapsed,
        "best_val_success": best_val,
        "best_val_step": best_step,
        "torch_rng": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda_rng"] = torch.cuda.get_rng_state_all()
    return state


def train(config: ExperimentConfig, out_dir: str | os.PathLike, *, resume: bool = False,
          on_step: Callable[[dict], None] | None = None, progress: bool | None = None) -> dict:
    """Train ``config`` into ``out_dir``; return a summary (steps, final loss, paths, steps/s).

    ``on_step(record)`` is called on every process after each step with that
    step's log record. ``progress`` None shows the tqdm bar only on a TTY.
    ``out_dir`` is locked for the run: a second run into it fails at once.
    """
    from tqdm import tqdm

    from siamevent.models import SiamEventNet

    from siamevent.threads import opencv_fork_safe, prefer_workqueue_threads

    out_dir = Path(out_dir)
    train_cfg = config.train
    prefer_workqueue_threads()
    if train_cfg.num_workers:
        opencv_fork_safe()
    if train_cfg.num_threads:
        torch.set_num_threads(train_cfg.num_threads)
    context = init_distributed(train_cfg.device)
    made_folders = missing_folders(out_dir)
    lock = contextlib.ExitStack()
    try:
        if context.is_main:
            lock.enter_context(exclusive_lock(out_dir / LOCK_FILE, f"--out {out_dir}"))
            # a killed run's half-written checkpoint (the lock says no writer is alive)
            remove_stale_temporaries(out_dir)
        torch.manual_seed(derive_seed(train_cfg.seed, 2))
        net = SiamEventNet(config.model).to(context.device)
        _freeze(net, train_cfg.frozen_layers)
        optimizer = torch.optim.SGD([p for p in net.parameters() if p.requires_grad], lr=train_cfg.lr_initial,
                                    momentum=train_cfg.momentum, weight_decay=train_cfg.weight_decay)
        start_epoch, start_step, global_step, elapsed_before = 0, 0, 0, 0.0
        best_val, best_step = -math.inf, -1
        resume_path = out_dir / RESUME_FILE
        new_paths: list[Path] = []
        if resume:
            try:
                payload = read_checkpoint(resume_path, map_location=context.device)
            except CheckpointError as exc:
                kept = [name for name in (BEST_FILE, FINAL_FILE) if (out_dir / name).is_file()]
                keep = f" (--init-weights {out_dir / kept[0]} starts from its weights)" if kept else ""
                raise CheckpointError(f"{exc}; this run cannot be resumed: start a new --out{keep}") from exc
            if "optimizer" not in payload or "trainer" not in payload:
                raise CheckpointError(f"{resume_path}: holds weights only, no optimizer/trainer state to resume from")
            _check_resumable(payload["config"], config, resume_path)
            load_weights(net, payload["model"], str(resume_path))
            optimizer.load_state_dict(payload["optimizer"])
            state = payload["trainer"]
            start_epoch, start_step = int(state["epoch"]), int(state["step_in_epoch"])
            global_step, elapsed_before = int(state["global_step"]), float(state["elapsed_s"])
            best_val = float(state.get("best_val_success", -math.inf))
            best_step = int(state.get("best_val_step", -1))
            torch.set_rng_state(state["torch_rng"].cpu())
            if "cuda_rng" in state and torch.cuda.is_available():
                torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda_rng"]])
            if context.is_main:
                _truncate_log(out_dir / LOG_FILE, global_step)
        elif (out_dir / RESUME_FILE).exists():
            raise ConfigError(
                f"{out_dir}: already holds a training run ({RESUME_FILE}); pass --resume to continue it "
                "or choose a new --out directory"
            )
        else:
            if train_cfg.init_weights:
                _load_initial_weights(net, config, train_cfg.init_weights)
            if train_cfg.init_backbone:
                _load_backbone(net, train_cfg.init_backbone)
            if context.is_main:
                new_paths = [out_dir / name for name in (LOG_FILE, "config.json") if not (out_dir / name).exists()]
                new_paths += made_folders
                (out_dir / LOG_FILE).write_text("")  # out_dir exists: the lock made it
        try:
            if context.is_main:
                config.save(out_dir / "config.json")
            barrier(context)

            model: nn.Module = PairForward(net, load_teacher(config, context.device), train_cfg.train_template_backbone,
                                           train_cfg.distill_target, train_cfg.distill_feature_weight,
                                           train_cfg.frozen_layers if train_cfg.frozen_statistics else ())
            term_weights = {"distill": train_cfg.distill_weight, "distill_features": train_cfg.distill_feature_weight,
                            "scale": train_cfg.scale_weight}
            if context.enabled:
                model = nn.parallel.DistributedDataParallel(
                    model, device_ids=[context.device.index] if context.device.type == "cuda" else None
                )
            model.train()
            steps = steps_per_epoch(config, context.world_size)
            dataset = PairDataset(config)

            validator = None
            if train_cfg.val_dir and context.is_main:
                from siamevent.training.validation import Validator

                from siamevent.evaluation.protocol import Protocol

                validator = Validator(train_cfg.val_dir, train_cfg.val_split, train_cfg.val_tracker,
                                      train_cfg.val_tracker_set, Protocol(train_cfg.val_protocol, train_cfg.val_segments))
        except BaseException:
            # A run that fails before its first step (a missing --val or split, an unreadable
            # teacher) leaves no half-made run directory that a corrected command would trip over.
            lock.close()  # its file would keep the folder from being removed
            remove_what_was_made(new_paths)
            raise
        total_steps = steps * train_cfg.epochs
        bar = tqdm(total=total_steps, initial=min(global_step, total_steps), unit="step",
                   disable=(not context.is_main) or (None if progress is None else not progress))
        run_start = time.perf_counter()
        steps_this_run = 0
        loss_value = math.nan
        log = open(out_dir / LOG_FILE, "a") if context.is_main else None

        def checkpoint(epoch: int, next_step: int) -> None:
            if context.is_main:
                elapsed = elapsed_before + time.perf_counter() - run_start
                save_checkpoint(resume_path, net, config, optimizer=optimizer,
                                trainer_state=_trainer_state(epoch, next_step, global_step, elapsed,
                                                             best_val, best_step))
            barrier(context)

        def validate(record: dict) -> None:
            nonlocal best_val, best_step
            if validator is None:
                return
            result = validator(net)
            model.train()  # through PairForward, so fixed statistics stay fixed
            record.update(val_success=round(result.success, 4), val_sequences=result.per_sequence,
                          val_seconds=round(result.seconds, 1))
            if result.one_pass_success is not None:
                record["val_ope_success"] = round(result.one_pass_success, 4)
            if train_cfg.keep_val_checkpoints:
                save_checkpoint(out_dir / VAL_CHECKPOINT_DIR / f"step_{record['step']:07d}.pt", net, config)
            if result.success > best_val:
                best_val, best_step = result.success, record["step"]
                save_checkpoint(out_dir / BEST_FILE, net, config)
            bar.write(f"step {record['step']}: val success {result.success:.3f} "
                      f"(best {best_val:.3f} at step {best_step}; {result.seconds:.0f} s)")

        # One loader for the whole run, its workers kept from epoch to epoch: a worker holds the
        # sequences, decoded frames and edge initialisations it has read, and a new worker per
        # epoch read them all again (the first few hundred steps of every epoch ran at about
        # half speed). The sampler is told each epoch's batches before the loader is iterated.
        batches = EpochBatches(start_epoch, steps, train_cfg.batch_size, context, start_step)
        loader = torch.utils.data.DataLoader(
            dataset, batch_sampler=batches, collate_fn=collate_pairs, num_workers=train_cfg.num_workers,
            timeout=LOADER_TIMEOUT_S if train_cfg.num_workers else 0,
            persistent_workers=train_cfg.num_workers > 0,
        )
        ending: BaseException | None = None
        mixed_precision = train_cfg.amp and context.device.type == "cuda"
        scaler = torch.amp.GradScaler("cuda", enabled=mixed_precision)
        try:
            for epoch in range(start_epoch, train_cfg.epochs):
                lr = train_cfg.learning_rate(epoch)
                for group in optimizer.param_groups:
                    group["lr"] = lr
                first = start_step if epoch == start_epoch else 0
                batches.epoch, batches.start_step = epoch, first
                for step_in_epoch, batch in enumerate(_watched(loader, out_dir), start=first):
                    with torch.autocast(context.device.type, dtype=torch.float16, enabled=mixed_precision):
                        output = model(batch)
                        terms = {}
                        if isinstance(output, tuple):
                            output, terms = output
                        logistic = balanced_logistic_loss(output, train_cfg.label_radius, batch.get("negatives"),
                                                          train_cfg.label_sigma)
                        loss = logistic + sum(term_weights[name] * term for name, term in terms.items())
                    # The log's "loss" is the logistic loss alone, comparable across runs with and
                    # without the other terms (logged as "distill", "distill_features" and "scale").
                    loss_value = mean_across_processes(float(logistic.detach()), context)
                    total_value = mean_across_processes(float(loss.detach()), context)
                    if not (math.isfinite(loss_value) and math.isfinite(total_value)):
                        # Checked before the update, so the weights in memory and on disk stay good.
                        raise TrainingDivergedError(
                            f"{out_dir}: the loss became {total_value} at step {global_step + 1}; training stopped. "
                            f"{RESUME_FILE} keeps the last good checkpoint and no {FINAL_FILE} was written; "
                            "lower train.lr_initial (--set train.lr_initial=...) and start a new --out"
                        )
                    optimizer.zero_grad(set_to_none=True)
                    scaler.scale(loss).backward()
                    scaler.step(optimizer)  # optimizer.step(), unless loss scaling found inf gradients
                    scaler.update()
                    global_step += 1
                    steps_this_run += 1
                    record = {
                        "epoch": epoch, "step": global_step, "loss": loss_value, "lr": lr,
                        "time": round(elapsed_before + time.perf_counter() - run_start, 3),
                    }
                    for name, term in terms.items():
                        record[name] = mean_across_processes(float(term.detach()), context)
                    last_step = epoch == train_cfg.epochs - 1 and step_in_epoch + 1 == steps
                    if global_step % train_cfg.val_every_steps == 0 or last_step:
                        validate(record)
                    if log is not None:
                        log.write(json.dumps(record) + "\n")
                        log.flush()
                    bar.update(1)
                    postfix = {"epoch": epoch, "loss": f"{loss_value:.4f}"}
                    if best_step >= 0:
                        postfix["val"] = f"{best_val:.3f}@{best_step}"
                    bar.set_postfix(postfix)
                    if on_step is not None:
                        on_step(record)
                    if global_step % train_cfg.checkpoint_every_steps == 0 and step_in_epoch + 1 < steps:
                        checkpoint(epoch, step_in_epoch + 1)
                checkpoint(epoch + 1, 0)
        except KeyboardInterrupt as exc:
            # Ctrl-C or SIGTERM: a fresh one, raised once the workers have stopped, for the
            # caught one's traceback holds the loader's iterator, and with it the workers.
            ending = type(exc)()
        except Exception as exc:
            death = loader_worker_death(exc, loader)
            if death is None:
                raise
            if death.by_sigterm:
                # `pkill -f` terminates the trainer and its worker, in either order: whichever
                # signal is handled first, the run ends as terminated, its checkpoint kept.
                ending = Terminated()
            else:
                ending = TrainingError(
                    f"{out_dir}: the data-loader worker died ({death.text.rstrip('. ')}); a worker killed by signal 9 "
                    "was most often stopped by the kernel's out-of-memory killer (each worker holds the split's "
                    f"events and frames: run fewer jobs beside it). {RESUME_FILE} keeps the last checkpoint: "
                    "rerun the same command with --resume"
                )
        finally:
            # The persistent workers end with the last reference to their loader; once one has
            # died, torch's SIGCHLD handler would report each death again from the loader's destructor.
            with _child_deaths_ignored(ending is not None):
                del loader
            bar.close()
            if log is not None:
                log.close()
        if ending is not None:
            raise ending
        seconds = time.perf_counter() - run_start
        if context.is_main:
            save_checkpoint(out_dir / FINAL_FILE, net, config)
        barrier(context)
        return {
            "out_dir": str(out_dir),
            "steps": global_step,
            "steps_this_run": steps_this_run,
            "final_loss": loss_value,
            "steps_per_s": steps_this_run / seconds if seconds > 0 else math.nan,
            "model": str(out_dir / FINAL_FILE),
            "best_val_success": best_val if best_step >= 0 else None,
            "best_val_step": best_step if best_step >= 0 else None,
            "world_size": context.world_size,
            "device": str(context.device),
        }
    finally:
        lock.close()
        shutdown(context)
