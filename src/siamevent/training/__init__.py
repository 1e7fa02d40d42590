"""Training: configs, pairs, loss, trainer, checkpoints, distributed setup.

Submodules are imported on use (``from siamevent.training.trainer import train``)
so that ``siamevent.models`` can import the configs without pulling the trainer in.
"""
