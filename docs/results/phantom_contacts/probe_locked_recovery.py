"""Train as `autoserl train ARGS...` until the first recovery whose move ends blocked, then print
the TCP, the held object, the arm joints near their limits and every contact with a force or a
penetration; pull straight up at full action for 15 steps, printing the same; exit.

    python docs/results/phantom_contacts/probe_locked_recovery.py train --task usb_insertion \
        --steps 700 --seed 50 ... --env-options '{"enable_pcm": true}' --run-dir RUN

With the page's command it stops in episode 3 at env step 653, as the published run's
interventions.csv has it."""
import os, sys
import numpy as np
from autoserl.intervention import moves
from autoserl import trainer as tr

ENV = {}
orig_init = tr.Trainer.__init__
def init(self, env, *a, **k):
    ENV["env"] = env
    orig_init(self, env, *a, **k)
tr.Trainer.__init__ = init

def dump(u, label):
    task = u.task
    art = task.agent.robot
    q = np.asarray(art.get_qpos()).reshape(-1)
    lim = np.asarray(art.get_qlimits()).reshape(-1, 2)
    near = [(i, round(float(q[i]), 4), lim[i].round(4).tolist()) for i in range(len(q))
            if q[i] - lim[i, 0] < 0.02 or lim[i, 1] - q[i] < 0.02]
    contacts = []
    for c in task.scene.px.get_contacts():
        names = [b.entity.name for b in c.bodies]
        imp = sum(np.linalg.norm(p.impulse) for p in c.points) / task.scene.px.timestep
        sep = min(p.separation for p in c.points) if c.points else None
        if imp > 0.05 or (sep is not None and sep < 0):
            contacts.append((names, round(float(imp), 2), None if sep is None else round(float(sep) * 1000, 3)))
    print(label, "tcp", np.round(task.tcp_pose(), 5).tolist(), "held", np.round(task.held_pose(), 5).tolist() if hasattr(task, "held_pose") else "",
          "force", np.round(task.wrench[:3], 2).tolist(), "pen_mm", round(task.penetration * 1000, 3),
          "near_limits", near, "contacts", contacts, flush=True)

orig_next = moves.Move.next_action
def next_action(self, pose):
    a = orig_next(self, pose)
    if self.outcome == "blocked" and self.settle_tolerance is not None:
        env = ENV["env"]
        u = env.unwrapped
        dump(u, "BLOCKED")
        for k in range(15):
            obs, r, term, trunc, info = env.step(np.array([0, 0, 1, 0, 0, 0], np.float32))
            dump(u, f"PULL{k}")
        os._exit(0)
    return a
moves.Move.next_action = next_action

from autoserl.cli import main
sys.exit(main(sys.argv[1:]))
