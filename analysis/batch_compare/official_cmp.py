"""Official side (marlbenchmark/on-policy at /tmp/onpolicy_full, run in /tmp/offvenv):
loads ours.pt (written by ours_dump.py), copies our actor/critic weights, Adam states
and ValueNorm statistics into the official R_MAPPOPolicy / R_MAPPO, fills the official
SharedReplayBuffer with the same episodes, computes the official returns/advantages
and runs R_MAPPO.train() (ppo_epoch 10, num_mini_batch 1, data_chunk_length 10) twice:
  native : the official recurrent_generator (chunks of 10 over the flattened
           (thread, agent, time) sequence),
  aligned: chunks per episode [0-9], [10-19], [20-24 + 5 padded rows] like ours
           (padded rows: active_mask 0; ValueNorm updated on active rows only).
Prints every comparison with our learner's numbers.
Run:  /tmp/offvenv/bin/python official_cmp.py [ours.pt]
"""
import sys
import warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "/tmp/onpolicy_full")
import numpy as np
import torch
from gym import spaces

from onpolicy.config import get_config
from onpolicy.algorithms.r_mappo.algorithm.rMAPPOPolicy import R_MAPPOPolicy
from onpolicy.algorithms.r_mappo.r_mappo import R_MAPPO
from onpolicy.utils.shared_buffer import SharedReplayBuffer

torch.set_num_threads(1)
PATH = sys.argv[1] if len(sys.argv) > 1 else "/tmp/cmp_helper/ours.pt"
rec = torch.load(PATH, weights_only=False)
CID = rec["critic_id"]
AID = [m for m in rec["module_ids"] if m != CID][0]
b = rec["batch"][AID]
snap0 = rec["snapshots"][0]

ARGS = ("--env_name MPE --algorithm_name rmappo --experiment_name check --scenario_name simple_spread "
        "--num_agents 3 --num_landmarks 3 --seed 1 --n_training_threads 1 --n_rollout_threads 128 "
        "--num_mini_batch 1 --episode_length 25 --num_env_steps 20000000 --ppo_epoch 10 --use_ReLU "
        "--gain 0.01 --lr 7e-4 --critic_lr 7e-4").split()
args = get_config().parse_known_args(ARGS)[0]

# ------------------------------------------------------------------ layout
obs_b, state_b = b["obs"]["obs"].numpy(), b["obs"]["state"].numpy()
S, L = obs_b.shape[:2]
assert S % 3 == 0
E = S // 3  # agent episodes (3 sequences each: 10 + 10 + 5 real + bootstrap row + pad)


def per_ep(x):
    x = x.numpy() if torch.is_tensor(x) else x
    return x.reshape(E, 3 * L, *x.shape[2:])


lm = per_ep(b["loss_mask"]).astype(bool)
assert lm[:, :25].all() and not lm[:, 25:].any(), "episodes are not 25 real steps + bootstrap"
T = 25
groups = {}
for e in range(E):
    groups.setdefault(per_ep(state_b)[e, :T].tobytes(), []).append(e)
assert all(len(g) == 3 for g in groups.values()), [len(g) for g in groups.values()]
N, M = len(groups), 3
emap = np.array(list(groups.values()))  # [N, M] -> agent-episode index
print(f"batch: {S} sequences of {L}; {E} agent episodes in {N} envs x {M} agents")


def to_tnm(x):
    """our per-episode [E, 30, ...] -> official [T, N, M, ...] (real steps)."""
    x = per_ep(x)[:, :T]
    return x[emap].transpose(2, 0, 1, *range(3, x.ndim + 1))


obs = to_tnm(obs_b)                    # [T,N,M,18]
share = to_tnm(state_b)                # [T,N,M,55]
acts = to_tnm(b["actions"].numpy())[..., None].astype(np.float32)
logp_ours = to_tnm(b["action_logp"].numpy())[..., None]
vpred_ours = to_tnm(b["vf_preds"].numpy())[..., None]
vt_ours = to_tnm(b["value_targets"].numpy())[..., None]
adv_ours = to_tnm(b["advantages"].numpy())[..., None]
rew = to_tnm(b["rewards"].numpy())[..., None]
print("reward identical over agents:", bool((rew == rew[:, :, :1]).all()),
      " share_obs identical over agents:", bool((share == share[:, :, :1]).all()),
      " time feature (share[...,-1]) at t=0,1,24:", share[0, 0, 0, -1], share[1, 0, 0, -1], share[24, 0, 0, -1])
h_ours = b["state_in"]["h"].numpy().reshape(E, 3, -1)[emap]          # [N,M,3,64] at t=0,10,20
hc_ours = b["critic_state_in"].numpy().reshape(E, 3, -1)[emap]


# ------------------------------------------------------------------ official objects
AMAP = {"_obs_in.0": "base.feature_norm", "_obs_in.1": "base.mlp.fc1.0", "_obs_in.3": "base.mlp.fc1.2",
        "_trunk.0": "base.mlp.fc2.0.0", "_trunk.2": "base.mlp.fc2.0.2", "_gru": "rnn.rnn",
        "_gru_out_norm": "rnn.norm", "_pi_head": "act.action_out.linear"}
CMAP = {"_net.0": "base.feature_norm", "_net.1": "base.mlp.fc1.0", "_net.3": "base.mlp.fc1.2",
        "_net.4": "base.mlp.fc2.0.0", "_net.6": "base.mlp.fc2.0.2", "_gru": "rnn.rnn",
        "_gru_out_norm": "rnn.norm", "_v_head": "v_out"}


def off_to_ours(name, mp):
    for ours, off in mp.items():
        if name.startswith(off + "."):
            return ours + name[len(off):]
    raise KeyError(name)


def build(snap):
    policy = R_MAPPOPolicy(args, spaces.Box(-np.inf, np.inf, (obs.shape[-1],)),
                           spaces.Box(-np.inf, np.inf, (share.shape[-1],)), spaces.Discrete(5))
    trainer = R_MAPPO(args, policy)
    for net, opt, mid, mp in ((policy.actor, policy.actor_optimizer, AID, AMAP),
                              (policy.critic, policy.critic_optimizer, CID, CMAP)):
        sd = {n: snap[mid][off_to_ours(n, mp)] for n in net.state_dict()}
        for n, v in sd.items():
            assert tuple(v.shape) == tuple(net.state_dict()[n].shape), (n, v.shape)
        net.load_state_dict(sd)
        adam = snap[mid]["__adam__"]
        for n, p in net.named_parameters():
            st = adam.get(off_to_ours(n, mp), {})
            if st:
                opt.state[p] = {k: (v.clone() if torch.is_tensor(v) else v) for k, v in st.items()}
    vn = trainer.value_normalizer
    for k in ("running_mean", "running_mean_sq", "debiasing_term"):
        getattr(vn, k).data.copy_(snap[CID]["value_norm." + k].reshape(getattr(vn, k).shape))
    return policy, trainer


policy, trainer = build(snap0)
g_ours = snap0[AID]["__adam__"]["__groups__"][0]
g_off = {k: v for k, v in policy.actor_optimizer.param_groups[0].items() if k != "params"}
print("Adam groups ours :", {k: g_ours[k] for k in ("lr", "betas", "eps", "weight_decay", "amsgrad")})
print("Adam groups off  :", {k: g_off[k] for k in ("lr", "betas", "eps", "weight_decay", "amsgrad")})
print("Adam state copied: actor step",
      [v.get("step") for k, v in snap0[AID]["__adam__"].items() if k.startswith("_gru.weight_ih")])
print("ValueNorm in:", {k: float(snap0[CID]["value_norm." + k]) for k in ("running_mean", "running_mean_sq", "debiasing_term")})

# ------------------------------------------------------------------ rollout-time quantities recomputed
masks = np.ones((T + 1, N, M, 1), np.float32)
masks[0] = 0.0   # after_update(): masks[0] = masks[-1] = 0 (done)
masks[T] = 0.0   # the 25-step limit is a done (use_proper_time_limits False)
rnn = np.zeros((T + 1, N, M, 1, 64), np.float32)
rnn_c = np.zeros_like(rnn)
logp_off = np.zeros_like(logp_ours)
vpred_off = np.zeros((T + 1, N, M, 1), np.float32)
with torch.no_grad():
    a, c = policy.actor, policy.critic
    h = torch.zeros(N * M, 1, 64)
    hc = torch.zeros(N * M, 1, 64)
    for t in range(T):
        mk = torch.from_numpy(masks[t].reshape(N * M, 1))
        x, h = a.rnn(a.base(torch.from_numpy(obs[t].reshape(N * M, -1))), h, mk)
        lp, _ = a.act.evaluate_actions(x, torch.from_numpy(acts[t].reshape(N * M, 1)))
        logp_off[t] = lp.numpy().reshape(N, M, 1)
        xc, hc = c.rnn(c.base(torch.from_numpy(share[t].reshape(N * M, -1))), hc, mk)
        vpred_off[t] = c.v_out(xc).numpy().reshape(N, M, 1)
        rnn[t + 1] = h.numpy().reshape(N, M, 1, 64)
        rnn_c[t + 1] = hc.numpy().reshape(N, M, 1, 64)


def rel(a_, b_):
    a_, b_ = np.asarray(a_, np.float64), np.asarray(b_, np.float64)
    return float(np.linalg.norm(a_ - b_) / max(np.linalg.norm(b_), 1e-30))


def maxabs(a_, b_):
    return float(np.abs(np.asarray(a_, np.float64) - np.asarray(b_, np.float64)).max())


print("\n== rollout quantities: official step-by-step recomputation vs our batch")
print(f"  action logp     : max|d|={maxabs(logp_off, logp_ours):.3e} rel={rel(logp_off, logp_ours):.3e}")
print(f"  value preds(norm): max|d|={maxabs(vpred_off[:T], vpred_ours):.3e} rel={rel(vpred_off[:T], vpred_ours):.3e}")
for j, t in enumerate((0, 10, 20)):
    print(f"  actor  GRU state t={t:2d}: max|d|={maxabs(rnn[t, :, :, 0], h_ours[:, :, j]):.3e};"
          f"  critic GRU state: max|d|={maxabs(rnn_c[t, :, :, 0], hc_ours[:, :, j]):.3e}")
    rnn[t, :, :, 0] = h_ours[:, :, j]      # use our stored states where ours has them
    rnn_c[t, :, :, 0] = hc_ours[:, :, j]

# ------------------------------------------------------------------ buffer + returns
buf = SharedReplayBuffer(args, M, spaces.Box(-np.inf, np.inf, (obs.shape[-1],)),
                         spaces.Box(-np.inf, np.inf, (share.shape[-1],)), spaces.Discrete(5))
assert buf.obs.shape[:3] == (T + 1, N, M), buf.obs.shape
buf.obs[:T] = obs
buf.share_obs[:T] = share
buf.rnn_states[:] = rnn
buf.rnn_states_critic[:] = rnn_c
buf.actions[:] = acts
buf.action_log_probs[:] = logp_ours
buf.value_preds[:T] = vpred_ours
buf.rewards[:] = rew
buf.masks[:] = masks
buf.active_masks[:] = 1.0
buf.compute_returns(np.zeros((N, M, 1), np.float32), trainer.value_normalizer)
ret = buf.returns[:T]
denorm = trainer.value_normalizer.denormalize
raw_off = ret - denorm(buf.value_preds[:T])
raw_ours = vt_ours - denorm(vpred_ours)
print("\n== returns / advantages (official compute_returns + train() normalisation vs ours)")
print(f"  value targets   : max|d|={maxabs(ret, vt_ours):.3e} rel={rel(ret, vt_ours):.3e}  (|R| mean {np.abs(ret).mean():.3f})")
print(f"  raw advantages  : max|d|={maxabs(raw_off, raw_ours):.3e} rel={rel(raw_off, raw_ours):.3e}")
std_ = raw_off.std()
adv_off_norm = (raw_off - raw_off.mean()) / (std_ + 1e-5)
print(f"  raw adv mean {raw_off.mean():.5f} std {std_:.5f}; ours std used max(1e-4,std): ratio of scales "
      f"(std+1e-5)/std - 1 = {1e-5 / std_:.2e}")
print(f"  normalised adv  : max|d|={maxabs(adv_off_norm, adv_ours):.3e} rel={rel(adv_off_norm, adv_ours):.3e}")


# ------------------------------------------------------------------ training runs
def sd_copy(net):
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


def run(kind):
    policy, trainer = build(snap0)
    out = {"snaps": [], "ret": [], "grads": [], "vn": [], "adv": None}
    orig_gen = buf.recurrent_generator

    def rec_gen(advantages, num_mini_batch, L_):
        out["adv"] = advantages.copy()
        if kind == "native":
            return orig_gen(advantages, num_mini_batch, L_)
        if kind == "full":
            return aligned_generator(advantages, T, starts=(0,))
        return aligned_generator(advantages, L_)

    buf.recurrent_generator = rec_gen
    vn = trainer.value_normalizer
    orig_vn_update = vn.update
    cur = {}
    if kind in ("aligned", "full"):
        vn.update = lambda x: orig_vn_update(x[torch.as_tensor(cur["act"].reshape(-1) > 0)])
    orig_ppo = trainer.ppo_update

    def ppo(sample, update_actor=True):
        cur["act"] = sample[8]
        out["snaps"].append((sd_copy(policy.actor), sd_copy(policy.critic)))
        r = orig_ppo(sample, update_actor)
        out["ret"].append({"value_loss": float(r[0]), "critic_grad_norm": float(r[1]),
                           "policy_loss": float(r[2]), "entropy": float(r[3]),
                           "actor_grad_norm": float(r[4])})
        out["grads"].append(({n: p.grad.clone() for n, p in policy.actor.named_parameters() if p.grad is not None},
                             {n: p.grad.clone() for n, p in policy.critic.named_parameters() if p.grad is not None}))
        out["vn"].append({k: float(getattr(vn, k).reshape(-1)[0]) for k in ("running_mean", "running_mean_sq", "debiasing_term")})
        return r

    trainer.ppo_update = ppo
    trainer.prep_training()
    trainer.train(buf)
    out["snaps"].append((sd_copy(policy.actor), sd_copy(policy.critic)))
    del buf.recurrent_generator
    return out


def aligned_generator(advantages, Lc, starts=(0, 10, 20)):
    n_idx, m_idx, s_idx = np.meshgrid(np.arange(N), np.arange(M), np.array(starts), indexing="ij")
    n_idx, m_idx, s_idx = n_idx.ravel(), m_idx.ravel(), s_idx.ravel()
    C = len(n_idx)
    tt = s_idx[None, :] + np.arange(Lc)[:, None]          # [L, C]
    real = tt < T
    tc = np.minimum(tt, T - 1)

    def g(x, pad=0.0):
        y = x[tc, n_idx[None], m_idx[None]].copy()
        y[~real] = pad
        return y.reshape(Lc * C, *x.shape[3:])

    yield (g(buf.share_obs[:T]), g(buf.obs[:T]), buf.rnn_states[s_idx, n_idx, m_idx],
           buf.rnn_states_critic[s_idx, n_idx, m_idx], g(buf.actions), g(buf.value_preds[:T]),
           g(buf.returns[:T]), g(buf.masks[:T], 1.0), g(buf.active_masks[:T]),
           g(buf.action_log_probs), g(advantages), g(buf.available_actions[:T], 1.0))


OUR_A = {off: None for off in ()}
snaps_u = rec["snapshots"]
logs_u, gn_u = rec["logs"], rec["grad_norms"]


def ours_epoch(i):
    lg = logs_u[i]
    return {"value_loss": lg[(CID, "vf_loss")], "policy_loss": lg[(AID, "policy_loss")],
            "entropy": lg[(AID, "entropy")], "actor_grad_norm": gn_u[i][AID],
            "critic_grad_norm": gn_u[i][CID]}


def delta_table(out, k_end, label):
    print(f"  parameter change after {label}: rel = |d_off - d_ours| / |d_ours| per tensor")
    worst = 0.0
    for j, (net, mid, mp) in enumerate(((policy.actor, AID, AMAP), (policy.critic, CID, CMAP))):
        for n, _ in net.named_parameters():
            on = off_to_ours(n, mp)
            du = (snaps_u[k_end][mid][on] - snaps_u[0][mid][on]).numpy()
            do = (out["snaps"][k_end][j][n] - out["snaps"][0][j][n]).numpy()
            r_ = rel(do, du)
            worst = max(worst, r_)
            print(f"    {'actor ' if j == 0 else 'critic'} {n:28s} |d_ours|={np.linalg.norm(du):.4e} rel={r_:.3e}")
    print(f"    worst rel {worst:.3e}")


results = {}
for kind in ("aligned", "native"):
    out = run(kind)
    results[kind] = out
    print(f"\n================ official run: {kind} chunking ================")
    print(f"  advantages handed to the generator vs ours: max|d|={maxabs(out['adv'], adv_ours):.3e} rel={rel(out['adv'], adv_ours):.3e}")
    n_ep = len(out["ret"])
    print(f"  epochs run: ours {len(gn_u)}, official {n_ep}")
    print("  epoch | quantity           official        ours            rel diff")
    for i in range(min(n_ep, len(gn_u))):
        ou = ours_epoch(i)
        for k in ("policy_loss", "entropy", "value_loss", "actor_grad_norm", "critic_grad_norm"):
            o, u = out["ret"][i][k], ou[k]
            flag = "  <--" if abs(o - u) > 1e-4 * max(abs(u), 1e-8) else ""
            print(f"  {i:5d} | {k:17s} {o: .8e} {u: .8e} {abs(o - u) / max(abs(u), 1e-12):.2e}{flag}")
    print("  ValueNorm after each update (official | ours):")
    for i in range(n_ep):
        vo = out["vn"][i]
        vu = {k: float(snaps_u[i + 1][CID]["value_norm." + k]) for k in vo}
        print(f"   {i}: " + "  ".join(f"{k}={vo[k]:.7e}|{vu[k]:.7e}" for k in vo))
    # epoch-1 gradients (official p.grad is after clipping; ours before)
    print("  epoch-1 gradients (official post-clip rescaled to pre-clip) vs ours pre-clip:")
    worst = 0.0
    for j, (mid, mp) in enumerate(((AID, AMAP), (CID, CMAP))):
        gn = out["ret"][0]["actor_grad_norm" if j == 0 else "critic_grad_norm"]
        scale = max(1.0, (gn + 1e-6) / args.max_grad_norm)
        for n, g in out["grads"][0][j].items():
            gu = rec["grads0"][(mid, off_to_ours(n, mp))]
            r_ = rel(g.numpy() * scale, gu.numpy())
            worst = max(worst, r_)
            if r_ > 1e-4:
                print(f"    {mid:>14s} {n:28s} |g_ours|={gu.norm():.4e} rel={r_:.3e}")
    print(f"    worst rel {worst:.3e}")
    delta_table(out, 1, "epoch 1")
    delta_table(out, min(n_ep, len(gn_u)), f"{min(n_ep, len(gn_u))} epochs")

# native vs aligned directly (the chunking effect alone, both official)
print("\n================ official native vs official aligned (chunking alone) ================")
for i in range(len(results["native"]["ret"])):
    a_, n_ = results["aligned"]["ret"][i], results["native"]["ret"][i]
    print(f"  {i}: " + "  ".join(f"{k}={abs(n_[k] - a_[k]) / max(abs(a_[k]), 1e-12):.2e}"
                                   for k in ("policy_loss", "entropy", "value_loss", "actor_grad_norm", "critic_grad_norm")))
for j, name in ((0, "actor"), (1, "critic")):
    g_a, g_n = results["aligned"]["grads"][0][j], results["native"]["grads"][0][j]
    print(f"  epoch-1 {name} grads rel diff per tensor:",
          {n: round(rel(g_n[n].numpy(), g_a[n].numpy()), 6) for n in g_a})

# reference: untruncated BPTT (one 25-step chunk per agent episode), epoch-1 gradients only
full = run("full")
print("\n================ epoch-1 gradients vs untruncated BPTT (official code, 25-step chunks) ================")
for j, name in ((0, "actor"), (1, "critic")):
    g_f = full["grads"][0][j]
    tot = {k: np.sqrt(sum(float(((results[k]["grads"][0][j][n] - g_f[n]) ** 2).sum()) for n in g_f)) /
              np.sqrt(sum(float((g_f[n] ** 2).sum()) for n in g_f)) for k in ("aligned", "native")}
    print(f"  {name}: |g - g_full| / |g_full| (all tensors): ours-like aligned chunks {tot['aligned']:.4f}, "
          f"official native chunks {tot['native']:.4f};  |g_full|={np.sqrt(sum(float((g_f[n]**2).sum()) for n in g_f)):.4e}")
