# Option: all eight perturbations of the paper (Sec. "One-step perturbations"), in its order. base.yaml
# already sets these; this file restores them on top of a suite that narrows the list (Meta-World).
perturbations: [blackout, overexposure, motion_blur, packet_loss, zero_fill, state_spike, random_state, data_loss]
