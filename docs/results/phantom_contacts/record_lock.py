"""Play evaluation 4's episode EP of a USB checkpoint with PhysX's persistent contact manifolds
on (the cell it trained in), record its actions up to two steps past the one where a phantom
contact appears (penetration > 5 mm), write them to OUT.npz, and replay them on fresh
evaluation envs with the manifolds on and off, each then pulled straight up for three steps.

    python docs/results/phantom_contacts/record_lock.py RUN EP OUT
"""
import sys
from pathlib import Path
import numpy as np
from autoserl.commands.train import _trainer_at_checkpoint
from autoserl.evaluation import episode_seed
from benchmark import make_eval_env

run, ep, out = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
trainer, config = _trainer_at_checkpoint(run, {"enable_pcm": True})
seed = trainer.evaluation_seed(4)
policy = trainer.evaluation_policy(seed)
env = trainer.eval_env
reset_seed = episode_seed(seed, ep)
obs, _ = env.reset(seed=reset_seed)
actions, pens, lock = [], [], None
for t in range(300):
    a = np.asarray(policy(obs), np.float32)
    obs, r, te, tr, info = env.step(a)
    actions.append(a); pens.append(info["penetration"])
    if lock is None and info["penetration"] > 0.005:
        lock = t
        print("lock at step", t + 1, "penetration mm", round(1000 * info["penetration"], 3), "tcp", np.round(env.unwrapped.task.tcp_pose()[:3], 5), flush=True)
    if lock is not None and t >= lock + 2 or te or tr:
        break
print("reset seed", reset_seed, "steps", len(actions))
actions = np.asarray(actions)
np.savez(out, reset_seed=reset_seed, actions=actions)
for pcm in (True, False):
    e = make_eval_env("usb_insertion", enable_pcm=pcm)
    e.reset(seed=reset_seed)
    deepest = 0.0
    for a in actions:
        _, _, te, tr, info = e.step(a); deepest = max(deepest, info["penetration"])
        if te or tr: break
    z0 = e.unwrapped.task.tcp_pose()[2]
    for _ in range(3):
        _, _, te, tr, info = e.step(np.array([0, 0, 1, 0, 0, 0], np.float32))
    z1 = e.unwrapped.task.tcp_pose()[2]
    print("pcm", pcm, "replay deepest mm", round(1000 * deepest, 3), "pull 3 steps moved mm", round(1000 * (z1 - z0), 2), flush=True)
    e.close()
