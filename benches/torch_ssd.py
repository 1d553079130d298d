"""The PyTorch reference of `ssd bench --suite compare`.

The same Condition-Prompted-Unet, DDPM, twin-Q critic and Adam/EMA updates as the Rust crates
(ssd-model, ssd-critic, ssd-train's Algorithm 1), built from the specification that `ssd bench`
passes in (so the two never drift apart), timed the same way: one item, then one repetition
as a warm-up, then `repeats` repetitions of `steps` items each (one item each where the first
took over a second; only the warm-up where it alone took longer than 10 s), and
the peak resident memory of each case measured from a reset of the kernel's high-water mark.

Run by `ssd bench` in the virtual environment that `cargo xtask setup-bench` makes; by hand:

    .tools/bench-venv/bin/python benches/torch_ssd.py --spec SPEC.json --out OUT.json

SPEC.json is a list of cases; OUT.json gets one result per case. Nothing here is copied from the
SSD authors' code: it follows our Rust modules, one to one (see crates/ssd-model/src/unet.rs).
"""

import argparse
import gc
import json
import math
import re
import sys
import time
import warnings

# torch warns at import when NumPy is absent; nothing here uses NumPy.
warnings.filterwarnings("ignore", message="Failed to initialize NumPy")

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402

LONG_MS = 10_000.0


def reset_peak_rss():
    """Resets VmHWM (Linux >= 4.0); returns False where the kernel refuses."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_rss_kb():
    with open("/proc/self/status") as f:
        return int(re.search(r"VmHWM:\s+(\d+)", f.read()).group(1))


# ---------------------------------------------------------------------------------------------
# The network (crates/ssd-model/src/unet.rs)


class TimeEmbedding(nn.Module):
    """Sinusoidal features of the diffusion step, then Linear(dim, 4 dim) -> Mish -> Linear."""

    def __init__(self, features, out):
        super().__init__()
        self.first = nn.Linear(features, 4 * features)
        self.second = nn.Linear(4 * features, out)
        half = features // 2
        scale = math.log(10000.0) / (max(half, 2) - 1)
        self.register_buffer("freqs", torch.exp(-torch.arange(half, dtype=torch.float32) * scale))

    def forward(self, t):
        args = t[:, None] * self.freqs[None, :]
        return self.second(F.mish(self.first(torch.cat([args.sin(), args.cos()], dim=1))))


class ConvBlock(nn.Module):
    """x + Mish(LN(conv(Mish(LN(conv(x))) + time))), kernel k over the token axis, zero padding."""

    def __init__(self, width, kernel, conv):
        super().__init__()
        self.kernel = kernel
        self.conv = conv
        if conv == "conv1d":
            self.first = nn.Conv1d(width, width, kernel, padding=kernel // 2)
            self.second = nn.Conv1d(width, width, kernel, padding=kernel // 2)
        else:  # "im2col": the Rust form, a Linear over the k neighbouring tokens
            self.first = nn.Linear(kernel * width, width)
            self.second = nn.Linear(kernel * width, width)
        self.first_norm = nn.LayerNorm(width)
        self.second_norm = nn.LayerNorm(width)

    def temporal_conv(self, x, layer):
        if self.conv == "conv1d":
            return layer(x.transpose(1, 2)).transpose(1, 2)
        length = x.shape[1]
        pad = self.kernel // 2
        padded = F.pad(x, (0, 0, pad, pad))
        windows = [padded[:, k : k + length] for k in range(self.kernel)]
        return layer(torch.cat(windows, dim=2))

    def forward(self, x, time):
        h = F.mish(self.first_norm(self.temporal_conv(x, self.first)))
        h = h + time
        h = F.mish(self.second_norm(self.temporal_conv(h, self.second)))
        return x + h


class TransformerLayer(nn.Module):
    """Pre-LN: x + Attn(LN(x)), then x + FF(LN(x)); exact GELU."""

    def __init__(self, width, heads, ff_mult):
        super().__init__()
        self.heads = heads
        self.attn_norm = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.attn_out = nn.Linear(width, width)
        self.ff_norm = nn.LayerNorm(width)
        self.ff_in = nn.Linear(width, ff_mult * width)
        self.ff_out = nn.Linear(ff_mult * width, width)

    def forward(self, x):
        b, length, width = x.shape
        hd = width // self.heads
        qkv = self.qkv(self.attn_norm(x)).reshape(b, length, 3, self.heads, hd)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
        context = F.scaled_dot_product_attention(q, k, v)
        x = x + self.attn_out(context.transpose(1, 2).reshape(b, length, width))
        return x + self.ff_out(F.gelu(self.ff_in(self.ff_norm(x))))


class Stage(nn.Module):
    def __init__(self, width, time_dim, prompt_dim, cfg, conv):
        super().__init__()
        self.time = nn.Linear(time_dim, width)
        self.prompt = nn.Linear(prompt_dim, width)
        self.convs = nn.ModuleList(
            ConvBlock(width, cfg["conv_kernel"], conv) for _ in range(cfg["conv_blocks"])
        )
        self.layers = nn.ModuleList(
            TransformerLayer(width, cfg["heads"], cfg["ff_mult"]) for _ in range(cfg["depth"])
        )

    def forward(self, x, time, prompts):
        length = x.shape[1]
        time = self.time(time)[:, None, :]
        for conv in self.convs:
            x = conv(x, time)
        h = torch.cat([x, self.prompt(prompts)], dim=1) + time
        for layer in self.layers:
            h = layer(h)
        return h[:, :length]


class ConditionPromptedUnet(nn.Module):
    def __init__(self, cfg, shape, conv):
        super().__init__()
        dim = cfg["dim"]
        widths = [m * dim for m in cfg["dim_mults"]]
        levels = len(widths)
        tokens = shape["horizon"] + 1
        multiple = 1 << (levels - 1)
        self.tokens = tokens
        self.padded = -(-tokens // multiple) * multiple
        token_dim = shape["obs_dim"] + shape["action_dim"]
        self.token_embed = nn.Linear(token_dim, dim)
        if cfg.get("positional", "learned") == "learned":
            self.position = nn.Parameter(torch.randn(self.padded, dim) * 0.02)
        else:
            self.position = None
        self.time_embed = TimeEmbedding(dim, dim)
        self.value_embed = nn.Linear(1, dim)
        self.goal_embed = nn.Linear(shape["goal_dim"], dim)
        self.down = nn.ModuleList(Stage(w, dim, dim, cfg, conv) for w in widths)
        self.merge = nn.ModuleList(nn.Linear(2 * widths[i], widths[i + 1]) for i in range(levels - 1))
        self.split = nn.ModuleList(nn.Linear(widths[i + 1], 2 * widths[i]) for i in range(levels - 1))
        self.fuse = nn.ModuleList(nn.Linear(2 * widths[i], widths[i]) for i in range(levels - 1))
        self.up = nn.ModuleList(Stage(widths[i], dim, dim, cfg, conv) for i in range(levels - 1))
        self.head_norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, token_dim)

    def forward(self, x, t, goal, value):
        b, tokens, _ = x.shape
        time = self.time_embed(t)
        prompts = torch.cat([self.value_embed(value)[:, None], self.goal_embed(goal)[:, None]], 1)
        h = self.token_embed(x)
        if self.padded > tokens:
            h = F.pad(h, (0, 0, 0, self.padded - tokens))
        if self.position is not None:
            h = h + self.position[None]
        levels = len(self.down)
        skips = []
        for level, stage in enumerate(self.down):
            h = stage(h, time, prompts)
            if level + 1 < levels:
                skips.append(h)
                bb, length, width = h.shape
                h = self.merge[level](h.reshape(bb, length // 2, 2 * width))
        for level in reversed(range(levels - 1)):
            y = self.split[level](h)
            bb, length, _ = y.shape
            h = y.reshape(bb, 2 * length, y.shape[2] // 2)
            h = self.fuse[level](torch.cat([h, skips.pop()], dim=2))
            h = self.up[level](h, time, prompts)
        return self.head(self.head_norm(h))[:, :tokens]


# ---------------------------------------------------------------------------------------------
# The DDPM (crates/ssd-model/src/diffusion.rs)


class Diffusion:
    def __init__(self, n_timesteps, shape, prediction):
        s = 0.008

        def f(n):
            return math.cos((n / n_timesteps + s) / (1 + s) * math.pi / 2) ** 2

        betas = [min(max(1 - f(n + 1) / f(n), 0.0), 0.999) for n in range(n_timesteps)]
        abar, p = [], 1.0
        for beta in betas:
            p *= 1 - beta
            abar.append(p)
        prev = [1.0] + abar[:-1]
        self.n = n_timesteps
        self.abar = abar
        self.var = [betas[i] * (1 - prev[i]) / (1 - abar[i]) for i in range(n_timesteps)]
        self.c1 = [betas[i] * math.sqrt(prev[i]) / (1 - abar[i]) for i in range(n_timesteps)]
        self.c2 = [(1 - prev[i]) * math.sqrt(1 - betas[i]) / (1 - abar[i]) for i in range(n_timesteps)]
        self.abar_t = torch.tensor(abar, dtype=torch.float32)
        self.obs = shape["obs_dim"]
        tokens, width = shape["horizon"] + 1, shape["obs_dim"] + shape["action_dim"]
        w = torch.ones(tokens, width)
        w[0, : self.obs] = 0.0  # the inpainted state is not in the loss
        self.weights = w[None]
        self.prediction = prediction
        self.tokens, self.width = tokens, width

    def inpaint(self, x, state):
        x = x.clone()
        x[:, 0, : self.obs] = state
        return x

    def loss(self, model, x0, state, goal, value):
        b = x0.shape[0]
        steps = torch.randint(0, self.n, (b,))
        noise = torch.randn_like(x0)
        a = self.abar_t[steps][:, None, None]
        x_noisy = self.inpaint(x0 * a.sqrt() + noise * (1 - a).sqrt(), state)
        out = model(x_noisy, steps.float(), goal, value)
        target = noise if self.prediction == "epsilon" else x0
        return ((out - target) ** 2 * self.weights).mean()

    @torch.inference_mode()
    def sample(self, model, state, goal, value, init_scale=1.0, step_scale=1.0):
        b = state.shape[0]
        x = self.inpaint(torch.randn(b, self.tokens, self.width) * init_scale, state)
        for n in reversed(range(self.n)):
            t = torch.full((b,), float(n))
            out = model(x, t, goal, value)
            if self.prediction == "epsilon":
                x0 = x * math.sqrt(1 / self.abar[n]) - out * math.sqrt(1 / self.abar[n] - 1)
            else:
                x0 = out
            x0 = x0.clamp(-1, 1)
            mean = x0 * self.c1[n] + x * self.c2[n]
            if n > 0:
                std = math.sqrt(max(self.var[n], 1e-20)) * step_scale
                x = mean + torch.randn_like(x) * std
            else:
                x = mean
            x = self.inpaint(x, state)
        return x


# ---------------------------------------------------------------------------------------------
# The critic (crates/ssd-critic) and one iteration of Algorithm 1 (crates/ssd-train)


def q_network(inputs, hidden):
    sizes = [inputs] + list(hidden) + [1]
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            layers.append(nn.Mish())
    return nn.Sequential(*layers)


class TwinQ(nn.Module):
    def __init__(self, inputs, hidden):
        super().__init__()
        self.q1 = q_network(inputs, hidden)
        self.q2 = q_network(inputs, hidden)

    def forward(self, x):
        return self.q1(x), self.q2(x)


@torch.no_grad()
def blend(target, online, keep):
    """target = keep * target + (1 - keep) * online, parameter by parameter."""
    t = [p for p in target.parameters()]
    o = [p for p in online.parameters()]
    torch._foreach_lerp_(t, o, 1.0 - keep)


class SsdIteration:
    """Critic update on y(x, g'), the diffusion model's update conditioned on (g', Q), EMA."""

    def __init__(self, spec, conv):
        shape = spec["shape"]
        self.shape = shape
        self.batch = spec["batch"]
        self.model = ConditionPromptedUnet(spec["unet"], shape, conv)
        self.ema = ConditionPromptedUnet(spec["unet"], shape, conv)
        self.ema.load_state_dict(self.model.state_dict())
        self.ema.requires_grad_(False)
        self.diffusion = Diffusion(spec["n_timesteps"], shape, spec["prediction"])
        c = spec["critic"]
        inputs = shape["obs_dim"] + shape["action_dim"] + shape["goal_dim"]
        self.online = TwinQ(inputs, c["hidden"])
        self.target = TwinQ(inputs, c["hidden"])
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.critic = c
        self.critic_optim = torch.optim.Adam(self.online.parameters(), lr=c["learning_rate"])
        self.model_optim = torch.optim.Adam(self.model.parameters(), lr=spec["learning_rate"])
        self.ema_cfg = spec["ema"]
        self.step = 0

    def params(self):
        return sum(p.numel() for p in self.model.parameters())

    def __call__(self):
        s = self.shape
        b, tokens = self.batch, s["horizon"] + 1
        obs, act, goal_dim = s["obs_dim"], s["action_dim"], s["goal_dim"]
        # A batch of windows (the Rust side samples it from a dataset: ~0.1 ms).
        traj = torch.rand(b, tokens, obs + act) * 2 - 1
        goals = torch.rand(b, goal_dim) * 2 - 1
        goal_step = torch.randint(-1, s["horizon"] + 1, (b,))
        self.step += 1

        # Critic: y = gamma^k inside the window, gamma * min Q'(s', a', g') outside.
        c = self.critic
        x = torch.cat([traj[:, 0, :obs], traj[:, 0, obs:], goals], dim=1)
        x_next = torch.cat([traj[:, 1, :obs], traj[:, 1, obs:], goals], dim=1)
        with torch.no_grad():
            q_next = torch.minimum(*self.target(x_next))[:, 0]
            inside = torch.pow(c["gamma"], goal_step.clamp(min=0).float())
            y = torch.where(goal_step >= 0, inside, c["gamma"] * q_next)[:, None]
        q1, q2 = self.online(x)
        td = 0.5 * ((q1 - y) ** 2).mean() + 0.5 * ((q2 - y) ** 2).mean()
        self.critic_optim.zero_grad(set_to_none=True)
        td.backward()
        self.critic_optim.step()
        if self.step % c["target_every"] == 0:
            blend(self.target, self.online, 1.0 - c["tau"])
        with torch.no_grad():
            value = torch.minimum(*self.online(x))

        # Diffusion model.
        loss = self.diffusion.loss(self.model, traj, traj[:, 0, :obs], goals, value)
        self.model_optim.zero_grad(set_to_none=True)
        loss.backward()
        self.model_optim.step()
        e = self.ema_cfg
        if self.step % e["every"] == 0:
            blend(self.ema, self.model, e["decay"])
        return loss.item()


# ---------------------------------------------------------------------------------------------
# Cases


def build(spec, conv):
    kind = spec["kind"]
    shape = spec["shape"]
    if kind == "ssd":
        it = SsdIteration(spec, conv)
        return it.params(), it
    model = ConditionPromptedUnet(spec["unet"], shape, conv)
    params = sum(p.numel() for p in model.parameters())
    diffusion = Diffusion(spec["n_timesteps"], shape, spec["prediction"])
    b = spec["batch"]
    tokens, width = shape["horizon"] + 1, shape["obs_dim"] + shape["action_dim"]
    state = torch.rand(b, shape["obs_dim"]) * 2 - 1
    goal = torch.rand(b, shape["goal_dim"]) * 2 - 1
    value = torch.rand(b, 1)
    if kind == "train":
        x0 = torch.rand(b, tokens, width) * 2 - 1
        optim = torch.optim.Adam(model.parameters(), lr=2e-4)

        def step():
            loss = diffusion.loss(model, x0, x0[:, 0, : shape["obs_dim"]], goal, value)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()

        return params, step
    if kind == "plan":
        model.eval()
        value = torch.full((b, 1), 0.2)

        def plan():
            diffusion.sample(model, state, goal, value)

        return params, plan
    raise SystemExit(f"unknown case kind {kind!r}")


def sync():
    """Waits for queued GPU work (a no-op on the CPU), so that the clock reads finished work."""
    if torch.cuda.is_available() and torch.get_default_device().type == "cuda":
        torch.cuda.synchronize()


def measure(spec, conv):
    torch.manual_seed(0)
    gc.collect()
    reset_ok = reset_peak_rss()
    start = peak_rss_kb() if reset_ok else None
    params, item = build(spec, conv)
    # As on the Rust side: an item that takes over a second is timed one at a time.
    t = time.perf_counter()
    item()
    sync()
    first_ms = 1e3 * (time.perf_counter() - t)
    steps = max(spec.get("steps", 1), 1) if first_ms < 1e3 else 1

    def run():
        t = time.perf_counter()
        for _ in range(steps):
            item()
        sync()
        return 1e3 * (time.perf_counter() - t) / steps

    warm = run()
    ms = [warm] if warm > LONG_MS else [run() for _ in range(max(spec["repeats"], 1))]
    return {
        "name": spec["name"],
        "parameters": params,
        "ms": ms,
        "peak_rss_kb": peak_rss_kb() if reset_ok else None,
        "start_rss_kb": start,
        "conv": conv,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spec", required=True, help="JSON list of cases (written by ssd bench)")
    parser.add_argument("--out", required=True, help="where to write the JSON results")
    parser.add_argument(
        "--conv",
        choices=["conv1d", "im2col"],
        default="conv1d",
        help="how the temporal convolutions run: nn.Conv1d (idiomatic PyTorch) or a Linear "
        "over the k neighbouring tokens (the Rust form); the maths are the same",
    )
    parser.add_argument(
        "--device",
        choices=["cpu", "cuda"],
        default="cpu",
        help="where the networks run: the CPU, or the first CUDA GPU (every tensor is made there)",
    )
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        sys.exit("--device cuda: this torch sees no CUDA GPU")
    torch.set_default_device(args.device)
    with open(args.spec) as f:
        cases = json.load(f)
    results = []
    for spec in cases:
        r = measure(spec, args.conv)
        want = spec.get("expected_parameters")
        if want is not None and want != r["parameters"]:
            sys.exit(
                f"case {spec['name']}: the PyTorch network has {r['parameters']} parameters, "
                f"the Rust one {want}: the two architectures differ"
            )
        print(f"{spec['name']}: {sorted(r['ms'])[len(r['ms']) // 2]:.1f} ms", file=sys.stderr)
        results.append(r)
    out = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "device": torch.cuda.get_device_name(0) if args.device == "cuda" else "cpu",
        "python": sys.version.split()[0],
        "results": results,
    }
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
