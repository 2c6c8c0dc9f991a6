# The other five perturbations of the paper (blackout, overexposure, packet loss, zero fill, state spike)
# on the project's ACT, with everything else as in metaworld_act.yaml (grid, seeds, methods, episodes).
# A separate rows table: its protocol (the perturbation list) differs from the main one's.
#   lerobot-care-sweep --config_path=configs/eval/ours/metaworld_act_five.yaml --env.task=<task> \
#     --policy_path=<act checkpoint for the task> --output_dir=results/metaworld_act/protocol_five/<task>
include: metaworld_act.yaml
perturbations: [blackout, overexposure, packet_loss, zero_fill, state_spike]
