"""Reference timings measured in the same run as `playfusion bench`: the same networks in PyTorch eager
(what a Python user would run), on the same threads. Not a test; launch_scripts/bench.sh runs it.

- language: sentence-transformers all-MiniLM-L6-v2, one instruction and batches of 64;
- policy: the CPU preset's PlayFusion network (config/model/cpu.yaml: small GroupNorm vision encoder,
  language MLP + VQ, FiLM U-Net (64, 128, 256) with a 25 % VQ bottleneck) sampling one chunk with DDIM 10
  and DDPM 50, with the same shapes and op sequence as the Rust model (weights random: timing only);
- train: one training update of that network (L_PlayFusion, backward, clipping, AdamW) at batch 32.
"""

import argparse
import json
import math
import os
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
import yaml


def median_ms(fn, iters):
    fn()
    out = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return statistics.median(out)


class Conv1dBlock(nn.Module):
    def __init__(self, cin, cout, k, groups):
        super().__init__()
        self.conv, self.norm = nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(groups, cout)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class ResBlock(nn.Module):
    def __init__(self, cin, cout, cond, k, groups):
        super().__init__()
        self.b1, self.b2 = Conv1dBlock(cin, cout, k, groups), Conv1dBlock(cout, cout, k, groups)
        self.film = nn.Linear(cond, 2 * cout)
        self.res = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        self.cout = cout

    def forward(self, x, c):
        h = self.b1(x)
        f = self.film(F.mish(c)).view(-1, 2, self.cout, 1)
        h = self.b2(h * f[:, 0] + f[:, 1])
        return h + self.res(x)


class Unet(nn.Module):
    def __init__(self, cfg, gdim):
        super().__init__()
        u = cfg["unet"]
        k, g, t = u["kernel_size"], u["group_norm_groups"], u["timestep_embed_dim"]
        self.tdim = t
        self.t1, self.t2 = nn.Linear(t, 4 * t), nn.Linear(4 * t, t)
        cond = t + gdim
        dims = [cfg["action_dim"]] + u["down_dims"]
        pairs = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(
                nn.ModuleList([ResBlock(a, b, cond, k, g), ResBlock(b, b, cond, k, g), nn.Identity() if last else nn.Conv1d(b, b, 3, 2, 1)])
            )
        mid = u["down_dims"][-1]
        self.mid = nn.ModuleList([ResBlock(mid, mid, cond, k, g) for _ in range(2)])
        self.up = nn.ModuleList()
        for a, b in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([ResBlock(2 * b, a, cond, k, g), ResBlock(a, a, cond, k, g), nn.ConvTranspose1d(a, a, 4, 2, 1)]))
        s = u["down_dims"][0]
        self.final = nn.Sequential(Conv1dBlock(s, s, k, g), nn.Conv1d(s, cfg["action_dim"], 1))
        self.q = round(mid * u["quantised_fraction"])
        self.codebook = nn.Parameter(torch.randn(u["vq"]["codebook_size"], self.q))

    def forward(self, x, k, gcond):
        half = self.tdim // 2
        freqs = torch.exp(torch.arange(half) * -(math.log(10000) / (half - 1)))
        arg = k.float()[:, None] * freqs[None]
        c = torch.cat([self.t2(F.mish(self.t1(torch.cat([arg.sin(), arg.cos()], 1)))), gcond], 1)
        x = x.transpose(1, 2)
        skips = []
        for r1, r2, ds in self.down:
            x = r2(r1(x, c), c)
            skips.append(x)
            x = ds(x)
        for m in self.mid:
            x = m(x, c)
        b, ch, t = x.shape
        z = x[:, : self.q].permute(0, 2, 1).reshape(b * t, self.q)
        idx = torch.cdist(z, self.codebook).argmin(1)
        e = self.codebook[idx]
        self.vq_loss = ((e - z.detach()) ** 2).mean() + ((z - e.detach()) ** 2).mean()
        zq = (z + (e - z).detach()).view(b, t, self.q).permute(0, 2, 1)
        x = torch.cat([zq, x[:, self.q :]], 1)
        for r1, r2, us in self.up:
            x = us(r2(r1(torch.cat([x, skips.pop()], 1), c), c))
        return self.final(x).transpose(1, 2)


class Vision(nn.Module):
    def __init__(self, v):
        super().__init__()
        c, g = v["base_channels"], v["group_norm_groups"]
        layers, cin = [nn.Conv2d(3, c, 3, 2, 1, bias=False), nn.GroupNorm(g, c), nn.ReLU()], c
        for cout in [c, 2 * c, 4 * c]:
            layers += [
                nn.Conv2d(cin, cout, 3, 2, 1, bias=False),
                nn.GroupNorm(g, cout),
                nn.ReLU(),
                nn.Conv2d(cout, cout, 3, 1, 1, bias=False),
                nn.GroupNorm(g, cout),
                nn.ReLU(),
            ]
            cin = cout
        self.net, self.head = nn.Sequential(*layers), nn.Linear(cin, v["feature_dim"])

    def forward(self, x):
        return self.head(F.adaptive_avg_pool2d(self.net(x * 2 - 1), 1).flatten(1))


def policy_bench(cfg, iters):
    to, cams = cfg["obs_horizon"], cfg["cameras"]
    lang = cfg["language"]
    gdim = lang["goal_dim"] + len(cams) * to * cfg["vision"]["feature_dim"] + to * cfg["state_dim"]
    unet, vision = Unet(cfg, gdim).eval(), Vision(cfg["vision"]).eval()
    mlp = nn.Sequential(nn.Linear(lang["embedding_dim"], lang["hidden_dim"]), nn.Mish(), nn.Linear(lang["hidden_dim"], lang["goal_dim"]))
    lcode = torch.randn(lang["vq"]["codebook_size"], lang["goal_dim"])
    n = cfg["diffusion"]["train_steps"]
    betas = [
        min(1 - math.cos(((i + 1) / n + 0.008) / 1.008 * math.pi / 2) ** 2 / math.cos((i / n + 0.008) / 1.008 * math.pi / 2) ** 2, 0.999)
        for i in range(n)
    ]
    abar = torch.cumprod(1 - torch.tensor(betas), 0)
    cam = cams[0]
    img = torch.rand(1, to, 3, cam["height"], cam["width"])
    state, z = torch.randn(1, to, cfg["state_dim"]), torch.randn(1, lang["embedding_dim"])

    @torch.no_grad()
    def sample(kind):
        phi = mlp(z)
        goal = lcode[torch.cdist(phi, lcode).argmin(1)]
        g = torch.cat([goal, vision(img.flatten(0, 1)).view(1, -1), state.view(1, -1)], 1)
        x = torch.randn(1, cfg["horizon"], cfg["action_dim"])
        steps = list(range(n - 1, -1, -1)) if kind == "ddpm" else list(range(n - n // 10, -1, -(n // 10)))
        for i, t in enumerate(steps):
            eps = unet(x, torch.full((1,), t), g)
            a_t = abar[t]
            x0 = ((x - (1 - a_t).sqrt() * eps) / a_t.sqrt()).clamp(-1, 1)
            if kind == "ddim":
                a_p = abar[steps[i + 1]] if i + 1 < len(steps) else torch.tensor(1.0)
                x = a_p.sqrt() * x0 + (1 - a_p).sqrt() * eps
            else:
                a_p = abar[t - 1] if t > 0 else torch.tensor(1.0)
                beta = 1 - a_t / a_p
                x = a_p.sqrt() * beta / (1 - a_t) * x0 + (1 - beta).sqrt() * (1 - a_p) / (1 - a_t) * x
                if t > 0:
                    x = x + ((1 - a_p) / (1 - a_t) * beta).sqrt() * torch.randn_like(x)
        return x

    return {
        "ddim10_chunk_ms_median": median_ms(lambda: sample("ddim"), iters),
        "ddpm50_chunk_ms_median": median_ms(lambda: sample("ddpm"), max(3, iters // 3)),
    }


def train_bench(cfg, batch, iters):
    """One training update of the whole network at `batch`: L_PlayFusion (diffusion loss + 0.5 x both VQ
    losses, straight-through), backward, global-norm clipping at 1.0 and AdamW (0.95, 0.999, 1e-6)."""
    to, cam, lang = cfg["obs_horizon"], cfg["cameras"][0], cfg["language"]
    gdim = lang["goal_dim"] + to * cfg["vision"]["feature_dim"] + to * cfg["state_dim"]
    unet, vision = Unet(cfg, gdim).train(), Vision(cfg["vision"]).train()
    mlp = nn.Sequential(nn.Linear(lang["embedding_dim"], lang["hidden_dim"]), nn.Mish(), nn.Linear(lang["hidden_dim"], lang["goal_dim"]))
    lcode = nn.Parameter(torch.randn(lang["vq"]["codebook_size"], lang["goal_dim"]))
    params = [*unet.parameters(), *vision.parameters(), *mlp.parameters(), lcode]
    opt = torch.optim.AdamW(params, lr=2.5e-4, betas=(0.95, 0.999), weight_decay=1e-6)
    n = cfg["diffusion"]["train_steps"]
    abar = torch.cumprod(1 - torch.linspace(1e-4, 0.02, n), 0)
    img = torch.rand(batch, to, 3, cam["height"], cam["width"])
    state, z = torch.randn(batch, to, cfg["state_dim"]), torch.randn(batch, lang["embedding_dim"])
    actions = torch.rand(batch, cfg["horizon"], cfg["action_dim"]) * 2 - 1

    def step():
        phi = mlp(z)
        e = lcode[torch.cdist(phi, lcode).argmin(1)]
        lvq = ((e - phi.detach()) ** 2).mean() + ((phi - e.detach()) ** 2).mean()
        g = torch.cat([phi + (e - phi).detach(), vision(img.flatten(0, 1)).view(batch, -1), state.view(batch, -1)], 1)
        noise, k = torch.randn_like(actions), torch.randint(0, n, (batch,))
        a = abar[k].view(-1, 1, 1)
        eps = unet(a.sqrt() * actions + (1 - a).sqrt() * noise, k, g)
        loss = F.mse_loss(eps, noise) + 0.5 * (unet.vq_loss + lvq)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()

    ms = median_ms(step, iters)
    return {"batch": batch, "train_step_ms_median": ms, "train_samples_per_s": batch / (ms / 1e3)}


def language_bench(iters):
    from sentence_transformers import SentenceTransformer

    m = SentenceTransformer(os.environ["PLAYFUSION_MINILM_DIR"], device="cpu")
    i = [0]

    def one():
        i[0] += 1
        m.encode([f"open the microwave {i[0]} times"])

    texts = [f"turn on the light switch number {k}" for k in range(64)]
    batch = median_ms(lambda: m.encode(texts, batch_size=64), max(3, iters // 4))
    return {"single_ms_median": median_ms(one, iters), "batch64_ms_median": batch, "batch64_sentences_per_s": 64 / (batch / 1e3)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="config/model/cpu.yaml")
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--train-batch", type=int, default=32)
    ap.add_argument("--only-train", action="store_true", help="measure the training update only")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    with open(args.model) as f:
        cfg = yaml.safe_load(f)
    out = {"torch": torch.__version__, "threads": torch.get_num_threads(), "train": train_bench(cfg, args.train_batch, args.iters)}
    if not args.only_train:
        out |= {"policy": policy_bench(cfg, args.iters), "language": language_bench(args.iters * 3)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
