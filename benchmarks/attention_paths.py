"""The attention messenger's two evaluations of Eq. 15-18 against the per-agent formula of
commit 240fc2e, forward + backward, by number of agents per environment.

``old`` gathers the ``k`` keys and values of every agent with advanced indexing and uses
batched ``(k, d) @ (d, 1)`` products (what ``AttentionMessenger.attend`` did up to
a8f4d9f); ``gather`` is today's per-agent path (``index_select``, elementwise products);
``dense`` today's ``(N, N)`` path. The total number of agents is fixed (``--agents``, split
into ``agents / N`` environments), so a row's times are comparable. Times are CPU time per
forward + backward call, the minimum over ``--repeats`` interleaved repeats, one thread.

    python benchmarks/attention_paths.py
    python benchmarks/attention_paths.py --sizes 8 32 128 256 1024 --agents 8192
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from ucmar.modules import AttentionMessenger
from ucmar.modules import messenger as messenger_module


def old_attend(m: AttentionMessenger, z, neighbours, mask):
    draft = m.w_msg(z)
    query = m.w_q(z)
    key_value = torch.cat([m.w_k(draft), m.w_v(draft)], dim=-1)
    *batch, n, f = key_value.shape
    k = neighbours.shape[-1]
    flat = key_value.reshape(-1, f)
    offset = torch.arange(flat.shape[0] // n).mul_(n).view(-1, 1, 1)
    gathered = flat[neighbours.reshape(-1, n, k) + offset].reshape(*batch, n, k, f)
    key_nb, value_nb = gathered.split([m.d_k, draft.shape[-1]], dim=-1)
    scores = (key_nb @ query.unsqueeze(-1)).squeeze(-1) / math.sqrt(m.d_k)
    alpha = messenger_module.masked_softmax(scores, mask)
    return (alpha.unsqueeze(-2) @ value_nb).squeeze(-2), alpha


def attend_with(m: AttentionMessenger, z, neighbours, mask, dense_max: int):
    """Today's ``attend`` with ``DENSE_MAX_AGENTS`` set to ``dense_max`` for the call."""
    limit = messenger_module.DENSE_MAX_AGENTS
    messenger_module.DENSE_MAX_AGENTS = dense_max
    try:
        return m.attend(z, neighbours, mask)[0]
    finally:
        messenger_module.DENSE_MAX_AGENTS = limit


def time_call(fn, z, repeats: int, calls: int) -> float:
    fn(z).pow(2).sum().backward()  # warm-up
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            fn(z).pow(2).sum().backward()
        best = min(best, (time.process_time() - t0) / calls)
    return best * 1e3


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[8, 32, 64, 128, 256, 1024])
    p.add_argument("--agents", type=int, default=8192, help="total agents per call")
    p.add_argument("--k", type=int, default=4)
    p.add_argument("--d", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--calls", type=int, default=5)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    m = AttentionMessenger(d=a.d)
    print("| N | envs | old ms | gather ms | dense ms | old / gather | old / dense | path used |")
    print("|---|---|---|---|---|---|---|---|")
    for n in a.sizes:
        envs = max(a.agents // n, 1)
        z = torch.randn(envs, n, a.d, requires_grad=True)
        neighbours = torch.randint(0, n, (envs, n, a.k))
        mask = torch.rand(envs, n, a.k) > 0.2
        times = {
            "old": time_call(lambda x, nb=neighbours, mk=mask: old_attend(m, x, nb, mk)[0], z,
                             a.repeats, a.calls),
            "gather": time_call(lambda x, nb=neighbours, mk=mask: attend_with(m, x, nb, mk, 0),
                                z, a.repeats, a.calls),
            "dense": time_call(lambda x, nb=neighbours, mk=mask: attend_with(m, x, nb, mk, 1 << 30),
                               z, a.repeats, a.calls),
        }
        used = "dense" if n <= messenger_module.DENSE_MAX_AGENTS else "gather"
        print(f"| {n} | {envs} | {times['old']:.1f} | {times['gather']:.1f} | "
              f"{times['dense']:.1f} | {times['old'] / times['gather']:.2f} | "
              f"{times['old'] / times['dense']:.2f} | {used} |")


if __name__ == "__main__":
    main()
