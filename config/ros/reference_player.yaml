# Parameters of the reference_player node (private namespace ~). Unknown keys, wrong types and
# values out of range stop the node with a one-line error.
scenario: ""             # scenario file whose reference is played; set by the launch file;
                         # "" = takeoff_land.yaml
config: ""               # npe.yaml for the horizon N and step dt; "" = package's npe.yaml
rate: 50.0               # [Hz] publishing rate of `reference`, (0, 1000]
duration: 0.0            # [s] playing time after start_delay; <= 0 = the scenario's duration
start_delay: 2.0         # [s] the start pose is held this long before the reference starts, >= 0
exit_at_end: true        # exit after `duration` (the launch files then shut everything down)
world_frame: world
