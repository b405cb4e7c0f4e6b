"""What is checked before any process starts: input a swarm could only fail on later.

Today each of these spawned the workers first and then failed every request or waited a
minute: a net whose weights cannot fit the swarm's memory budgets, an ``--images`` folder that
does not exist or holds no image. (``--config`` pointing to a folder, a ``--weights`` file that
is not a checkpoint and a hub port in use are refused where they are read.)
"""
from __future__ import annotations

from splitinfer.core.errors import UserError

MIB = 1 << 20


def check_fits(scenario) -> None:
    """Every layer fits some UAV, and all the net's weights fit the swarm's budgets together."""
    from splitinfer.core.costs import net_profile

    profile = net_profile(scenario.net)
    kinds = scenario.device_kinds()
    budgets = [k.memory_bytes for k in kinds]
    big = max(profile.layers, key=lambda l: l.weight_bytes)
    total = sum(l.weight_bytes for l in profile.layers)
    if big.weight_bytes > max(budgets):
        raise UserError(f"{scenario.net} cannot run on this swarm: its layer {big.index} alone needs "
                        f"{big.weight_bytes / MIB:.1f} MiB of weights, the largest UAV budget is "
                        f"{max(budgets) / MIB:.1f} MiB")
    if total > sum(budgets):
        raise UserError(f"{scenario.net} cannot run on this swarm: its weights need {total / MIB:.1f} MiB, "
                        f"the {len(kinds)} UAV(s) hold {sum(budgets) / MIB:.1f} MiB together; add UAVs")


def check_images(scenario, images_dir) -> None:
    if images_dir is None:
        return
    from splitinfer.core.images import image_set

    image_set(scenario.net, scenario.seed, images_dir)  # a one-line error for a missing or empty folder


def check_before_start(scenario, images_dir=None) -> None:
    check_fits(scenario)
    check_images(scenario, images_dir)


def check_hosts(conf) -> None:
    """Where the workers run goes with the clock, the backend and who starts the workers
    (``conf``: a :class:`~splitinfer.runtime.coordinator.LaunchConfig`)."""
    conf.hosts.check(conf.scenario.clock)
    if conf.hosts.radio == "tc" and conf.backend == "native":
        raise UserError("--radio tc is an emulated radio: it does not go with --backend native")
    if conf.hosts.hosts != "local" and (conf.external or conf.listen):
        raise UserError("--hosts netns starts its own workers on its own links: drop --external and --listen")
    if conf.hub and conf.router:
        raise UserError("--hub joins a router run elsewhere, --router makes this coordinator the router: not both")
    if conf.hub and conf.listen:
        raise UserError("--listen is where this coordinator listens; behind --hub it listens nowhere")
    if conf.hub and conf.hosts.hosts != "local":
        raise UserError("--hosts netns makes its own links: for a star across namespaces use --router, not --hub")
    if (conf.hub or conf.router) and (conf.hosts.radio == "tc" or conf.hosts.loss or conf.hosts.jitter_ms):
        raise UserError("--radio tc, --loss and --jitter act on the links between UAVs; in a star every link "
                        "ends at the hub: not with --router or --hub")
