"""Fitting the context GRU (:func:`tracker.context_learned.build_gru`): seeded, CPU, whole episodes.

Each episode is one sequence from a zero hidden state, as the belief runs it. Adam on the
per-cycle cross-entropy, early stopping on the validation episodes' loss (the best weights are
kept). One thread and a fixed seed make a run reproducible bit for bit on one machine.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from tracker.context_learned import build_gru, require_torch

__all__ = ["fit_gru", "predict_sequence"]


def _batch(torch, seqs: Sequence[tuple[np.ndarray, np.ndarray]]):
    n, f = len(seqs), seqs[0][0].shape[1]
    t_max = max(len(y) for _, y in seqs)
    x = np.zeros((n, t_max, f), dtype=np.float32)
    y = np.zeros((n, t_max), dtype=np.int64)
    mask = np.zeros((n, t_max), dtype=bool)
    for i, (xi, yi) in enumerate(seqs):
        x[i, :len(yi)], y[i, :len(yi)], mask[i, :len(yi)] = xi, yi, True
    return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(mask)


class _PlainProgress:
    """A line every 20 epochs, with the latest losses (without tqdm, or off a terminal)."""

    def __init__(self, total: int, desc: str) -> None:
        self.total, self.desc, self.n, self.note = total, desc, 0, ""

    def update(self, k: int = 1) -> None:
        self.n += k
        if self.n % 20 == 0 or self.n == self.total:
            print(f"{self.desc}: epoch {self.n}/{self.total} {self.note}", flush=True)

    def set_postfix_str(self, text: str) -> None:
        self.note = text

    def close(self) -> None:
        pass


def _progress(total: int, desc: str):
    """tqdm's bar on a terminal when tqdm is installed, else :class:`_PlainProgress`."""
    import sys

    if sys.stderr.isatty():
        try:
            from tqdm import tqdm

            return tqdm(total=total, desc=desc, unit="epoch", leave=False)
        except ModuleNotFoundError:
            pass
    return _PlainProgress(total, desc)


def fit_gru(train: Sequence[tuple[np.ndarray, np.ndarray]], val: Sequence[tuple[np.ndarray, np.ndarray]], *,
            num_classes: int, hidden: int = 24, epochs: int = 300, patience: int = 40, batch: int = 8,
            lr: float = 1e-2, seed: int = 0, progress: bool = True, class_weights: Sequence[float] | None = None,
            log: Callable[[str], None] | None = None) -> tuple[object, dict]:
    """Fit a GRU on (x (T, F) float32, y (T,) int) sequences; returns (network in eval mode, history).

    ``class_weights`` weigh the training loss per class (the validation loss stays unweighted).

    ``history``: ``train_loss``, ``val_loss`` per epoch, ``best_epoch``.
    """
    torch = require_torch()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        net = build_gru(train[0][0].shape[1], hidden, num_classes)
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        loss_fn = torch.nn.CrossEntropyLoss(reduction="sum")
        weighted = loss_fn if class_weights is None else torch.nn.CrossEntropyLoss(
            weight=torch.tensor(list(class_weights), dtype=torch.float32), reduction="sum")
        vx, vy, vm = _batch(torch, val) if val else (None, None, None)
        history: dict = {"train_loss": [], "val_loss": [], "best_epoch": 0}
        best, best_state, waited = np.inf, None, 0
        bar = _progress(epochs, "train-context") if progress else None
        for epoch in range(epochs):
            net.train()
            order = rng.permutation(len(train))
            total, count = 0.0, 0
            for s in range(0, len(order), batch):
                x, y, m = _batch(torch, [train[i] for i in order[s:s + batch]])
                logits, _ = net(x)
                loss = weighted(logits[m], y[m]) / m.sum()
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                opt.step()
                total += float(loss.detach()) * int(m.sum())
                count += int(m.sum())
            history["train_loss"].append(total / count)
            if vx is not None:
                net.eval()
                with torch.no_grad():
                    logits, _ = net(vx)
                    v = float(loss_fn(logits[vm], vy[vm]) / vm.sum())
            else:
                v = history["train_loss"][-1]
            history["val_loss"].append(v)
            if v < best - 1e-5:
                best, waited, history["best_epoch"] = v, 0, epoch
                best_state = {k: t.detach().clone() for k, t in net.state_dict().items()}
            else:
                waited += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"train {history['train_loss'][-1]:.3f} val {v:.3f}")
            if waited >= patience:
                break
        if bar is not None:
            bar.close()
        net.load_state_dict(best_state)
        net.eval()
        if log:
            log(f"best epoch {history['best_epoch'] + 1} of {len(history['val_loss'])}: validation loss {best:.4f}")
        return net, history
    finally:
        torch.set_num_threads(threads)


def predict_sequence(net, x: np.ndarray) -> np.ndarray:
    """(T, F) inputs -> (T, C) softmax outputs of one episode from a zero hidden state."""
    torch = require_torch()
    with torch.inference_mode():
        logits, _ = net(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[None])
        return torch.softmax(logits[0].double(), dim=-1).numpy()
