"""The HTP network of `common/src/htp` in PyTorch, for speed comparison with `cargo bench --bench htp`.

Same layers, widths and batch shapes as the Rust network (N = 3 agents, 100 main nodes x 12 ghosts,
20 history steps): forward at batch 1 and 32, and a training step (forward + backward + Adam) at
batch 32, on the CPU with as many threads as cores. Run: python3 htp/benches/htp_torch.py
(`--paired`: training steps on request, for `mantm bench htp --torch`). Needs torch from PyPI;
not part of the test path.
"""
import os
import statistics
import sys
import time

import torch
from torch import nn
import torch.nn.functional as F_

import argparse

F, D, HEADS, R = 5, 32, 4, 32
ARGS = argparse.ArgumentParser(description=__doc__)
ARGS.add_argument("--main", type=int, default=100)
ARGS.add_argument("--ghosts-per-main", type=int, default=12)
ARGS.add_argument("--reps", type=int, default=5)
ARGS.add_argument("--paired", action="store_true",
                  help="after the forward timings, time one training step per `step` line on stdin and print its ms "
                       "(`mantm bench htp --torch` alternates them with burn's steps)")
OPTS = ARGS.parse_args()
A, M, PER, HIST = 3, OPTS.main, OPTS.ghosts_per_main, 20
G, H = M * PER, HIST * A
MASK_BIAS = -1e9


def mlp(widths):
    layers = []
    for i, (a, b) in enumerate(zip(widths, widths[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(widths) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def split(x):
    b, n, d = x.shape
    return x.reshape(b, n, HEADS, d // HEADS).transpose(1, 2)


def merge(x):
    b, h, n, dh = x.shape
    return x.transpose(1, 2).reshape(b, n, h * dh)


def attend(q, k, v, mask):
    keep = (mask > 0.5)[:, None, None, :].expand(-1, q.shape[1], q.shape[2], -1)
    return F_.scaled_dot_product_attention(q, k, v, attn_mask=keep)


class Individual(nn.Module):
    def __init__(self):
        super().__init__()
        self.qkv, self.merge, self.update = nn.Linear(D, 3 * D), nn.Linear(D, D), mlp([2 * D, 2 * D, D])

    def forward(self, x, mask):
        q, k, v = self.qkv(x).split(D, 2)
        m = self.merge(merge(attend(split(q), split(k), split(v), mask)))
        return x + self.update(torch.cat([x, m], 2))


class Cross(nn.Module):
    def __init__(self):
        super().__init__()
        self.q, self.kv, self.merge = nn.Linear(D, D), nn.Linear(D, 2 * D), nn.Linear(D, D)
        self.update = mlp([2 * D, 2 * D, D])

    def forward(self, x, hist, mask):
        k, v = self.kv(hist).split(D, 2)
        m = self.merge(merge(attend(split(self.q(x)), split(k), split(v), mask)))
        return x + self.update(torch.cat([x, m], 2))


class Relation(nn.Module):
    def __init__(self, update):
        super().__init__()
        self.query, self.key = nn.Linear(D, R), nn.Linear(D, R, bias=False)
        self.distance = nn.Parameter(torch.rand(R) * 2 - 1)
        self.score = nn.Linear(R, 1, bias=False)
        self.has_update = update
        if update:
            self.vn, self.va = nn.Linear(D, D), nn.Linear(D, D)
            self.ua, self.un = mlp([2 * D, 2 * D, D]), mlp([2 * D, 2 * D, D])

    def forward(self, agents, nodes, dist, abias, nbias):
        u = self.query(agents).unsqueeze(2)
        v = self.key(nodes).unsqueeze(1)
        s = self.score(torch.relu(u + v + dist.unsqueeze(3) * self.distance)).squeeze(3)
        if not self.has_update:
            return agents, nodes, s
        am = torch.softmax(s + nbias, 2) @ self.vn(nodes)
        nm = torch.softmax(s.transpose(1, 2) + abias, 2) @ self.va(agents)
        return agents + self.ua(torch.cat([agents, am], 2)), nodes + self.un(torch.cat([nodes, nm], 2)), s


def select(inds, rels, agents, nodes, dist, amask, nmask):
    abias, nbias = bias(amask), bias(nmask)
    for ind, rel in zip(inds, rels):
        agents, nodes = ind(agents, amask), ind(nodes, nmask)
        agents, nodes, s = rel(agents, nodes, dist, abias, nbias)
    return s


def bias(mask):
    return ((mask - 1.0) * -MASK_BIAS).unsqueeze(1)


class Htp(nn.Module):
    def __init__(self, main_layers=1, ghost_layers=3):
        super().__init__()
        self.encoder = mlp([F, 32, 64, 128, 256, D])
        self.fself = nn.ModuleList(Individual() for _ in range(3))
        self.fcross = nn.ModuleList(Cross() for _ in range(3))
        self.mi = nn.ModuleList(Individual() for _ in range(main_layers))
        self.mr = nn.ModuleList(Relation(i + 1 < main_layers) for i in range(main_layers))
        self.gi = nn.ModuleList(Individual() for _ in range(ghost_layers))
        self.gr = nn.ModuleList(Relation(i + 1 < ghost_layers) for i in range(ghost_layers))

    def forward(self, b):
        sets = [b["agents"], b["main"], b["ghosts"], b["ah"], b["mh"], b["gh"]]
        enc = self.encoder(torch.cat([s[0] for s in sets], 1)).split([s[0].shape[1] for s in sets], 1)
        fused = []
        for i in range(3):
            own = self.fself[i](enc[i], sets[i][1])
            past = self.fself[i](enc[3 + i], sets[3 + i][1])
            fused.append(self.fcross[i](own, past, sets[3 + i][1]))
        ms = select(self.mi, self.mr, fused[0], fused[1], b["dam"], b["agents"][1], b["main"][1])
        gs = select(self.gi, self.gr, fused[0], fused[2], b["dag"], b["agents"][1], b["ghosts"][1])
        mlp_ = torch.log_softmax(ms + bias(b["main"][1]), 2)
        parent = b["parent"].unsqueeze(1).expand(-1, A, -1)
        return torch.log_softmax(gs + mlp_.gather(2, parent) + bias(b["ghosts"][1]), 2)


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.encoder = mlp([F, 2 * D, D])
        self.agents = Individual()
        self.relation = Relation(True)
        self.head = mlp([5 * D + 4 + 1, 64, 64, 1])

    def forward(self, b):
        sets = [b["agents"], b["main"], b["ghosts"]]
        enc = self.encoder(torch.cat([s[0] for s in sets], 1)).split([s[0].shape[1] for s in sets], 1)
        ag = self.agents(enc[0], b["agents"][1])
        ag, nodes, _ = self.relation(ag, enc[1], b["dam"], bias(b["agents"][1]), bias(b["main"][1]))

        def mean(x, m):
            return (x * m.unsqueeze(2)).sum(1) / m.sum(1, keepdim=True).clamp_min(1)

        gm = b["ghosts"][1]
        pooled = torch.cat([mean(ag, b["agents"][1]), mean(nodes, b["main"][1]), mean(enc[2], gm),
                            (enc[2] + bias(gm).transpose(1, 2)).max(1).values, b["globals"]], 1)
        near = (b["dag"] + ((gm - 1) * -1e3).unsqueeze(1)).min(2, keepdim=True).values
        x = torch.cat([ag, pooled.unsqueeze(1).expand(-1, A, -1), near], 2)
        return self.head(x).squeeze(2)


def batch(n, gen):
    def nodes(k):
        return (torch.rand(n, k, F, generator=gen), torch.ones(n, k))
    return {
        "agents": nodes(A), "main": nodes(M), "ghosts": nodes(G), "ah": nodes(H), "mh": nodes(H), "gh": nodes(H),
        "dam": torch.rand(n, A, M, generator=gen) * 2, "dag": torch.rand(n, A, G, generator=gen) * 2,
        "parent": (torch.arange(G) // PER).unsqueeze(0).expand(n, -1).contiguous(),
        "globals": torch.rand(n, 4, generator=gen),
    }


def timed(fn, reps):
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main():
    torch.set_num_threads(os.cpu_count() or 1)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    actor, critic = Htp(), Critic()
    params = sum(p.numel() for p in actor.parameters()) + sum(p.numel() for p in critic.parameters())
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {params} parameters")
    tag = f"n{A}_m{M}_g{G}"
    for n in (1, 32):
        b = batch(n, gen)
        with torch.no_grad():
            ms = timed(lambda: actor(b), OPTS.reps)
        print(f"torch forward {tag} b{n}: {ms:.2f} ms")
    b = batch(32, gen)
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=1e-4)
    actions = (torch.arange(32 * A) * 37 % G).reshape(32, A, 1)

    def step():
        opt.zero_grad()
        loss = -actor(b).gather(2, actions).mean() + critic(b).pow(2).mean()
        loss.backward()
        opt.step()

    if not OPTS.paired:
        print(f"torch train_step {tag} b32: {timed(step, OPTS.reps):.1f} ms")
        return
    step()
    print("ready", flush=True)
    for line in sys.stdin:
        if line.strip() != "step":
            break
        t = time.perf_counter()
        step()
        print(f"{(time.perf_counter() - t) * 1e3:.3f}", flush=True)


if __name__ == "__main__":
    main()
