# Copied from /work/shared/bench/sac_update_torch.py (the project's reference benchmark, 2026-12-13),
# unchanged below this header, so that `capture bench learner` can run it without /work/shared.
# It times one full SAC update in PyTorch on the CPU; see agent/PERF.md.
"""One full SAC update step in PyTorch (CPU), timed in-process.

Same shapes and math as candle_sac/src/main.rs (Stable-Baselines3 order of operations):
  1. actor sample on obs (graph kept): reparameterized tanh-Gaussian, log-prob with tanh correction
  2. temperature: loss = -(log_alpha * (logp + target_entropy).detach()).mean(), Adam step
  3. no-grad target: a2,logp2 = actor(obs2); backup = r + gamma*(1-d)*(min(Q1t,Q2t)(obs2,a2) - alpha*logp2)
  4. critic loss 0.5*(mse(Q1,backup)+mse(Q2,backup)), backward, Adam step (one optimizer, both critics)
  5. actor loss mean(alpha*logp - min(Q1,Q2)(obs, a_pi)), backward, Adam step (actor only)
  6. Polyak soft update of both target critics, tau = 0.005 (SB3's polyak_update loop)

obs_dim 66, act_dim 14, hidden 256x256, batch 256, Adam lr 3e-4, float32.
A fixed random batch is reused every update (replay-buffer sampling is not timed).

--fused: twin critics as one ensemble (weights [2, in, out], torch.baddbmm), the same
optimisation tried in candle, to see whether any gain is framework-specific.

Usage: python sac_update_torch.py --threads 2 [--fused] [--warmup 100 --blocks 7 --per-block 200]
Prints one JSON line.
"""
import argparse
import copy
import json
import math
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS, ACT, HID, BATCH = 66, 14, 256, 256
GAMMA, TAU, LR = 0.99, 0.005, 3e-4
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
HALF_LN_2PI = 0.5 * math.log(2 * math.pi)


def mlp(sizes):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = mlp([OBS, HID, HID, 2 * ACT])

    def forward(self, obs, eps=None):
        out = self.net(obs)
        mu, log_std = out[:, :ACT], out[:, ACT:]
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        if eps is None:
            eps = torch.randn_like(mu)
        u = mu + std * eps
        a = torch.tanh(u)
        # Normal(mu, std).log_prob(u) with u = mu + std*eps == -0.5 eps^2 - log_std - 0.5 ln(2 pi)
        logp = (-0.5 * eps.pow(2) - log_std - HALF_LN_2PI).sum(1, keepdim=True)
        # tanh correction (SB3 / rlkit form)
        logp = logp - torch.log(1 - a.pow(2) + 1e-6).sum(1, keepdim=True)
        return a, logp


class Ensemble(nn.Module):
    """Twin critics fused: weights [2, in, out], input [B, in] broadcast to [2, B, in]."""

    def __init__(self, dims=(OBS + ACT, HID, HID, 1)):
        super().__init__()
        self.w = nn.ParameterList()
        self.b = nn.ParameterList()
        for i, o in zip(dims[:-1], dims[1:]):
            bound = 1 / math.sqrt(i)
            self.w.append(nn.Parameter(torch.empty(2, i, o).uniform_(-bound, bound)))
            self.b.append(nn.Parameter(torch.empty(2, 1, o).uniform_(-bound, bound)))

    def forward(self, x):
        h = x.unsqueeze(0).expand(2, *x.shape)
        n = len(self.w)
        for k, (w, b) in enumerate(zip(self.w, self.b)):
            h = torch.baddbmm(b, h, w)
            if k + 1 < n:
                h = F.relu(h)
        return h  # [2, B, 1]


def polyak_update(params, target_params, tau):
    # verbatim logic of stable_baselines3.common.utils.polyak_update
    with torch.no_grad():
        for param, target_param in zip(params, target_params):
            target_param.data.mul_(1 - tau)
            torch.add(target_param.data, param.data, alpha=tau, out=target_param.data)


class Sac:
    def __init__(self, fused):
        self.fused = fused
        self.actor = Actor()
        if fused:
            self.q = Ensemble()
            self.qt = copy.deepcopy(self.q)
            q_params = list(self.q.parameters())
            self.q_pairs = (q_params, list(self.qt.parameters()))
        else:
            self.q1, self.q2 = mlp([OBS + ACT, HID, HID, 1]), mlp([OBS + ACT, HID, HID, 1])
            self.q1t, self.q2t = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
            q_params = list(self.q1.parameters()) + list(self.q2.parameters())
            self.q_pairs = (q_params, list(self.q1t.parameters()) + list(self.q2t.parameters()))
        for p in self.q_pairs[1]:
            p.requires_grad_(False)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.target_entropy = -float(ACT)
        self.pi_opt = torch.optim.Adam(self.actor.parameters(), lr=LR)
        self.q_opt = torch.optim.Adam(q_params, lr=LR)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=LR)

    def qmin(self, x, target=False):
        if self.fused:
            q = (self.qt if target else self.q)(x)
            return torch.min(q[0], q[1])
        if target:
            return torch.min(self.q1t(x), self.q2t(x))
        return torch.min(self.q1(x), self.q2(x))

    def critic_loss(self, x, backup):
        if self.fused:
            return (self.q(x) - backup).pow(2).mean()  # == 0.5*(mse1 + mse2)
        return 0.5 * (F.mse_loss(self.q1(x), backup) + F.mse_loss(self.q2(x), backup))

    def update(self, obs, act, rew, obs2, not_done, eps=(None, None)):
        a_pi, logp_pi = self.actor(obs, eps[0])
        alpha = self.log_alpha.exp().detach()
        alpha_loss = -(self.log_alpha * (logp_pi + self.target_entropy).detach()).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            a2, logp2 = self.actor(obs2, eps[1])
            qt = self.qmin(torch.cat([obs2, a2], 1), target=True)
            backup = rew + GAMMA * not_done * (qt - alpha * logp2)

        loss_q = self.critic_loss(torch.cat([obs, act], 1), backup)
        self.q_opt.zero_grad()
        loss_q.backward()
        self.q_opt.step()

        qpi = self.qmin(torch.cat([obs, a_pi], 1))
        loss_pi = (alpha * logp_pi - qpi).mean()
        self.pi_opt.zero_grad()
        loss_pi.backward()
        self.pi_opt.step()

        polyak_update(*self.q_pairs, TAU)
        self.last = (loss_q.item(), loss_pi.item(), self.log_alpha.item())
        return self.last[0]

    def set_check_weights(self):
        """Deterministic weights shared with candle_sac --check (net ids: actor 0, q1 1, q2 2)."""
        with torch.no_grad():
            for k, lin in enumerate(m for m in self.actor.net if isinstance(m, nn.Linear)):
                lin.weight.copy_(check_param(0, k, 0, lin.weight.shape))
                lin.bias.copy_(check_param(0, k, 1, lin.bias.shape, fan_in=lin.in_features))
            for n in (1, 2):
                for k, (i, o) in enumerate(zip((OBS + ACT, HID, HID), (HID, HID, 1))):
                    w = check_param(n, k, 0, (o, i))
                    b = check_param(n, k, 1, (o,), fan_in=i)
                    if self.fused:
                        self.q.w[k][n - 1].copy_(w.t())
                        self.q.b[k][n - 1].copy_(b.view(1, o))
                    else:
                        lins = [m for m in (self.q1 if n == 1 else self.q2) if isinstance(m, nn.Linear)]
                        lins[k].weight.copy_(w)
                        lins[k].bias.copy_(b)
            for p, pt in zip(*self.q_pairs):
                pt.copy_(p)


def check_param(net, layer, kind, shape, fan_in=None):
    c = 1.3 * net + 0.7 * layer + 0.3 * kind
    if len(shape) == 2:
        o, i = shape
        bound = 1 / math.sqrt(i)
        oo = torch.arange(o, dtype=torch.float64).view(o, 1)
        ii = torch.arange(i, dtype=torch.float64).view(1, i)
        return (bound * torch.sin(0.37 * oo + 0.11 * ii + c)).float()
    bound = 1 / math.sqrt(fan_in)
    return (bound * torch.sin(0.37 * torch.arange(shape[0], dtype=torch.float64) + c)).float()


def check_tensor(rows, cols, a, b, c, scale=1.0):
    r = torch.arange(rows, dtype=torch.float64).view(rows, 1)
    q = torch.arange(cols, dtype=torch.float64).view(1, cols)
    return (scale * torch.sin(a * r + b * q + c)).float()


def run_check(fused):
    """Same deterministic weights, batch and noise as `candle_sac plain|fused --check`: prints 3 updates."""
    sac = Sac(fused)
    sac.set_check_weights()
    obs = check_tensor(BATCH, OBS, 0.1, 0.7, 0.0)
    obs2 = check_tensor(BATCH, OBS, 0.13, 0.5, 0.2)
    act = check_tensor(BATCH, ACT, 0.3, 0.5, 1.0, 0.9)
    rew = check_tensor(BATCH, 1, 0.05, 0.0, 0.0)
    not_done = (torch.arange(BATCH) % 20 != 0).float().view(BATCH, 1)
    eps = (check_tensor(BATCH, ACT, 0.21, 0.33, 0.0), check_tensor(BATCH, ACT, 0.17, 0.41, 0.9))
    for k in range(3):
        sac.update(obs, act, rew, obs2, not_done, eps)
        lq, lpi, la = sac.last
        print(f"update {k}: loss_q {lq:.6e} loss_pi {lpi:.6e} log_alpha {la:.6e}")
    w = sac.actor.net[0].weight
    print(f"actor l1 weight sum {w.double().sum().item():.6e}")


def gemm_micro(args):
    x, w = torch.randn(BATCH, HID), torch.randn(HID, HID)
    for _ in range(50):
        F.linear(x, w)
    rates = []
    for _ in range(args.blocks):
        n = args.per_block * 10
        t = time.perf_counter()
        for _ in range(n):
            F.linear(x, w)
        rates.append(2.0 * BATCH * HID * HID * n / (time.perf_counter() - t) / 1e9)
    print(json.dumps({"impl": "torch-gemm-256x256x256", "threads": torch.get_num_threads(),
                      "median_gflops": round(statistics.median(rates), 1)}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fused", action="store_true")
    ap.add_argument("--check", action="store_true", help="deterministic cross-check against candle_sac --check")
    ap.add_argument("--gemm", action="store_true", help="only time a [256,256]x[256,256]^T matmul (GFLOP/s)")
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--blocks", type=int, default=7)
    ap.add_argument("--per-block", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.gemm:
        return gemm_micro(args)
    if args.check:
        return run_check(args.fused)

    obs = torch.randn(BATCH, OBS)
    act = torch.rand(BATCH, ACT) * 2 - 1
    rew = torch.randn(BATCH, 1)
    obs2 = torch.randn(BATCH, OBS)
    not_done = (torch.rand(BATCH, 1) < 0.95).float()

    sac = Sac(args.fused)
    last = 0.0
    for _ in range(args.warmup):
        last = sac.update(obs, act, rew, obs2, not_done)
    rates = []
    for _ in range(args.blocks):
        t = time.perf_counter()
        for _ in range(args.per_block):
            last = sac.update(obs, act, rew, obs2, not_done)
        rates.append(args.per_block / (time.perf_counter() - t))
    print(json.dumps({
        "impl": "torch-fused" if args.fused else "torch",
        "threads": torch.get_num_threads(),
        "median_updates_per_s": round(statistics.median(rates), 1),
        "blocks": [round(r, 1) for r in rates],
        "per_block": args.per_block,
        "last_loss_q": last,
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
