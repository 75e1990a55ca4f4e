# Fault management (thesis 2.2 step 3): what the joint does when the FDI isolates a component.
# Read by joint_fdi.online.fault_management.load_policy (the supervisor node, fdi_reaction_benchmark).
#
# action: none | warn | tolerate_motor_encoder | safe_stop   (in order of severity)
#   warn                    the controller carries on; the supervisor reports the verdict
#   tolerate_motor_encoder  the controller runs on theta_m^ = N (q + tau_J / K) (thesis 5.49)
#                           instead of the motor encoder (it reads no other sensor)
#   safe_stop               controlled braking for safe_stop.brake_s, then the inverter off
#                           (all switches open); latched until restart
# confirm_s: the verdict must persist this long (s of plant time) before its action is taken.
#   The FDI holds a verdict for 0.5 s after its last flag (joint_fdi.core.isolation.HOLD_S), so a
#   confirmation below 0.5 s does not filter a single-sample peak, only a verdict that changes.
fdi_reactions:
  confirm_s: 0.02               # default confirmation of every rule [s]
  latch_tolerate: true          # once tolerated, the motor encoder stays out of the loop
  default: {action: warn}       # any verdict not listed (a component added to the FDI later)
  safe_stop:
    brake_s: 0.3                # braking before the inverter is switched off [s]
    ramp_s: 0.15                # the reference velocity ramps to zero in this time [s]
    brake_torque_nm: 0.8        # motor torque limit while braking [N m] (<= controller limit)
  rules:
    # sensors the torque controller does not read: nothing to switch, report only
    link_encoder: {action: warn}
    torque_sensor: {action: warn}
    # the controller's only sensor: switch to its analytical redundancy
    motor_encoder: {action: tolerate_motor_encoder, confirm_s: 0.01}
    comm:motor_encoder: {action: tolerate_motor_encoder, confirm_s: 0.01}
    # one of q, theta_m, tau_J, not which one: the controller keeps its encoder
    position_torque_sensors: {action: warn}
    # the drive's current loop uses all three line currents (no tolerant current loop): a wrong
    # current feedback gives a wrong motor torque -- stop
    current_sensor_1: {action: safe_stop, confirm_s: 0.05}
    current_sensor_2: {action: safe_stop, confirm_s: 0.05}
    current_sensor_3: {action: safe_stop, confirm_s: 0.05}
    # inverter or motor (switch shorts/opens, phase and winding faults): stop, then open all
    # switches before a short draws current
    inverter_motor: {action: safe_stop, confirm_s: 0.05}
    # blocked link or motor, friction, gear: stop before the spring is wound up
    mechanics: {action: safe_stop, confirm_s: 0.05}
    unknown: {action: warn}
    # lost streams the controller does not use (the drive samples its own currents and bus)
    comm:link_encoder: {action: warn}
    comm:joint_torque: {action: warn}
    comm:line_currents: {action: warn}
    comm:bus_voltage: {action: warn}
    comm:switching: {action: warn}
    comm:i_q: {action: warn}
    comm:command: {action: warn}
    # components the FDI is being extended with
    bus_voltage_sensor: {action: warn}
    power_source: {action: safe_stop, confirm_s: 0.05}
    command: {action: safe_stop, confirm_s: 0.05}
  # while the controller runs on theta_m^ it depends on q and tau_J: losing one of them leaves
  # it without any position -- stop
  while_tolerating:
    link_encoder: {action: safe_stop, confirm_s: 0.05}
    torque_sensor: {action: safe_stop, confirm_s: 0.05}
    comm:link_encoder: {action: safe_stop, confirm_s: 0.05}
    comm:joint_torque: {action: safe_stop, confirm_s: 0.05}
