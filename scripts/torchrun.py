#!/usr/bin/python3
"""torchrun's launcher (torch.distributed.launcher, static rendezvous) for codetalker workers.

Debian's python3-torch 1.13 `torchrun` fails on Python 3.11 before starting any worker
(`AttributeError: 'NoneType' object has no attribute 'get'` in to_map: its --redirects default
is parsed to None). This calls the same launcher with redirects given explicitly:

  scripts/torchrun.py --nnodes 2 --node-rank 0 --nproc-per-node 2 \\
      --master-addr 10.0.0.1 --master-port 29500 -- codetalker --threads 4 train --config ...

Its agent on node 0 hosts the rendezvous store (TORCHELASTIC_USE_AGENT_STORE=True); the
workers get MASTER_ADDR, MASTER_PORT, RANK, WORLD_SIZE and LOCAL_RANK (docs/DISTRIBUTED.md).
"""
import argparse
import shutil
import sys

from torch.distributed.elastic.multiprocessing import Std
from torch.distributed.launcher.api import LaunchConfig, elastic_launch


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--nnodes", type=int, default=1)
    p.add_argument("--node-rank", type=int, default=0)
    p.add_argument("--nproc-per-node", type=int, default=1)
    p.add_argument("--master-addr", default="127.0.0.1")
    p.add_argument("--master-port", type=int, default=29500)
    p.add_argument("--max-restarts", type=int, default=0, help="restart all workers this often (use `resume auto`)")
    p.add_argument("command", nargs=argparse.REMAINDER)
    a = p.parse_args()
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not cmd:
        p.error("no command (e.g. -- codetalker train --config ...)")
    exe = shutil.which(cmd[0]) or cmd[0]
    cfg = LaunchConfig(min_nodes=a.nnodes, max_nodes=a.nnodes, nproc_per_node=a.nproc_per_node, run_id="codetalker",
                       rdzv_backend="static", rdzv_endpoint="%s:%d" % (a.master_addr, a.master_port),
                       rdzv_configs={"rank": a.node_rank}, max_restarts=a.max_restarts, redirects=Std.NONE,
                       tee=Std.NONE, monitor_interval=1)
    elastic_launch(cfg, entrypoint=exe)(*cmd[1:])  # raises ChildFailedError naming the failed rank


if __name__ == "__main__":
    sys.exit(main())
