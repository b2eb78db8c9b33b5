"""Our side: build MAPPO from tuned_examples/mappo_spread.yaml (num_env_runners=0,
128 envs x 25 steps = 3200 env steps per iteration), run WARM ordinary iterations,
then one more iteration with the learner instrumented (read-only monkeypatches on
the learner *instance*, nothing under /work/main is changed). Dumps to OUT:
  - the exact train batch the learner trained on (first minibatch = whole batch),
  - module weights + Adam states + ValueNorm buffers at the start of every epoch
    and after the last one,
  - per-epoch logged losses (policy_loss, entropy, vf_loss) and global grad norms
    per module before clipping, and the epoch-1 gradients per tensor.
Run:  source /work/main/.venv/bin/activate; RAY_ADDRESS=local python ours_dump.py
Env:  WARM (3), SEED (0), OUT (/tmp/cmp_helper/ours.pt)
"""
import os
import sys

os.environ.setdefault("RAY_ADDRESS", "local")
sys.path.insert(0, "/work/main")
sys.path.insert(0, "/work/main/benchmarks")

import numpy as np
import torch
import tree

from bench_common import tuned_mappg_config
from rllib_mappg.algorithms.mappg.mappg import CRITIC_MODULE_ID

WARM = int(os.environ.get("WARM", 3))
SEED = int(os.environ.get("SEED", 0))
OUT = os.environ.get("OUT", "/tmp/cmp_helper/ours.pt")

cfg = tuned_mappg_config("mappo_spread.yaml")
cfg = cfg.env_runners(num_env_runners=0, num_envs_per_env_runner=128).debugging(seed=SEED)
print("train_batch_size_per_learner", cfg.train_batch_size_per_learner,
      "num_epochs", cfg.num_epochs, "minibatch_size", cfg.minibatch_size,
      "use_value_clip", cfg.use_value_clip, "vf_clip_param", cfg.vf_clip_param,
      "grad_clip", cfg.grad_clip, cfg.grad_clip_by, "adam_eps", cfg.adam_eps,
      "use_aux_phase", cfg.use_aux_phase, "lr", cfg.lr, flush=True)
algo = cfg.build_algo()
for i in range(WARM):
    r = algo.train()
    print("warm iter", i, "return", r.get("env_runners", {}).get("episode_return_mean"), flush=True)

learner = algo.learner_group._learner
module_ids = list(learner.module.keys())
print("modules", module_ids)


def clone(x):
    return x.detach().clone() if torch.is_tensor(x) else (np.array(x) if isinstance(x, np.ndarray) else x)


def snapshot():
    snap = {}
    for mid in module_ids:
        m = learner.module[mid]
        snap[mid] = {k: v.detach().clone() for k, v in m.state_dict().items()}
        names = {id(p): n for n, p in m.named_parameters()}
        opt = {}
        for oname, optim in learner.get_optimizers_for_module(mid):
            for g in optim.param_groups:
                for p in g["params"]:
                    st = optim.state.get(p, {})
                    opt[names[id(p)]] = {k: clone(v) for k, v in st.items()}
            opt["__groups__"] = [{k: v for k, v in g.items() if k != "params"} for g in optim.param_groups]
        snap[mid]["__adam__"] = opt
    return snap


rec = {"snapshots": [], "grad_norms": [], "logs": [], "grads0": None, "batch": None}
_flag = {"on": False}

orig_update = learner._update


def patched_update(batch, **kw):
    rec["snapshots"].append(snapshot())
    if rec["batch"] is None:
        rec["batch"] = {mid: tree.map_structure(clone, dict(b)) for mid, b in batch.items()}
    return orig_update(batch, **kw)


learner._update = patched_update

orig_pp = learner.postprocess_gradients


def patched_pp(grads):
    norms, named = {}, {}
    for mid in module_ids:
        m = learner.module[mid]
        gs = []
        for n, p in m.named_parameters():
            ref = learner.get_param_ref(p)
            g = grads.get(ref)
            if g is not None:
                gs.append(g.detach())
                named[(mid, n)] = g.detach().clone()
        norms[mid] = float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in gs]))) if gs else 0.0
    rec["grad_norms"].append(norms)
    if rec["grads0"] is None:
        rec["grads0"] = named
    return orig_pp(grads)


learner.postprocess_gradients = patched_pp

orig_cl = learner.compute_losses


def patched_cl(*a, **kw):
    _flag["on"] = True
    rec["logs"].append({})
    try:
        out = orig_cl(*a, **kw)
    finally:
        _flag["on"] = False
    rec["logs"][-1]["__losses__"] = {k: float(v) for k, v in out.items()}
    return out


learner.compute_losses = patched_cl

orig_ld, orig_lv = learner.metrics.log_dict, learner.metrics.log_value


def patched_ld(d, *a, key=None, **kw):
    if _flag["on"]:
        for k, v in d.items():
            rec["logs"][-1][(key, k)] = float(v)
    return orig_ld(d, *a, key=key, **kw)


def patched_lv(key, value, *a, **kw):
    if _flag["on"]:
        rec["logs"][-1][key if isinstance(key, str) else tuple(key)] = float(value)
    return orig_lv(key, value, *a, **kw)


learner.metrics.log_dict = patched_ld
learner.metrics.log_value = patched_lv

r = algo.train()
rec["snapshots"].append(snapshot())
print("instrumented iter: epochs (updates) run", len(rec["grad_norms"]))
for i, (g, l) in enumerate(zip(rec["grad_norms"], rec["logs"])):
    print(i, {k: round(v, 6) for k, v in g.items()}, {str(k): round(v, 6) for k, v in l.items() if k != "__losses__"})
b = rec["batch"]
for mid, mb in b.items():
    print(mid, {k: (tuple(v.shape) if torch.is_tensor(v) else {kk: tuple(vv.shape) for kk, vv in v.items()} if isinstance(v, dict) else type(v))
                for k, v in mb.items()})
rec["module_ids"] = module_ids
rec["critic_id"] = CRITIC_MODULE_ID
torch.save(rec, OUT)
print("written", OUT)
algo.stop()
