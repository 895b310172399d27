"""The ABB arm bridge: an IRB120 behind the same rig keys as the sim, over the cri binary socket protocol.

    abb_protocol  frames of the protocol (pure)     abb_client  one socket, exact reads, deadlines
    frames        planar pose ↔ controller pose     safety      box, z floor, rotation, speeds, stop latch
    arm           the arm interface                 abb_arm     the ABB backend of it
    bridge        the zenoh service (rig keys)      settings    EDGETRACE_ARM_*
"""
