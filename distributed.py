"""Data-parallel workers for oe.py: the plumbing, kept out of the algorithm's file.

Started by torchrun (`python -m torch.distributed.run --nproc_per_node=N oe.py ...`), each worker
runs its own envs and replay buffer; the workers average their gradients and normaliser statistics,
which is how the HER code scales over MPI workers. In one process every function here does nothing
(or returns its input), so oe.py reads the same with and without workers.
"""
from __future__ import annotations

import os

import numpy as np
import torch
import torch.nn as nn


def init_from_environment():
    """Join the process group when started by torchrun (one worker per process)."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("gloo")


def world() -> tuple[int, int]:
    """(rank, number of workers): (0, 1) unless started by torchrun."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def allreduce_grads(*nets: nn.Module):
    """Average the gradients of nets over workers, in one flat all-reduce (one meeting of the workers)."""
    n = world()[1]
    if n > 1:
        grads = [p.grad for net in nets for p in net.parameters()]
        flat = torch.cat([g.flatten() for g in grads])
        torch.distributed.all_reduce(flat)
        flat /= n
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()


def allreduce_sum(x: np.ndarray) -> np.ndarray:
    """Elementwise sum over workers of a float64 array."""
    if world()[1] == 1:
        return x
    t = torch.from_numpy(np.ascontiguousarray(x, np.float64))
    torch.distributed.all_reduce(t)
    return t.numpy()


def broadcast_parameters(*nets: nn.Module):
    """Make every worker start from rank 0's networks."""
    if world()[1] > 1:
        for net in nets:
            for p in net.state_dict().values():
                torch.distributed.broadcast(p, src=0)


def gather_to_first(obj) -> list:
    """Every worker's obj, in rank order, on rank 0 (None elsewhere); every worker must call it."""
    rank, n = world()
    if n == 1:
        return [obj]
    gathered = [None] * n if rank == 0 else None
    torch.distributed.gather_object(obj, gathered, dst=0)
    return gathered


def barrier():
    if world()[1] > 1:
        torch.distributed.barrier()
