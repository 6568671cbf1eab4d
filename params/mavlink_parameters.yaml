# The vehicle's MAVLink parameters (the parameter protocol, SPEC §11).
#
# The table is fixed: a parameter's index is its position in this list, and
# param_count is the length of the list, for as long as the flight controller runs.
#
# Each entry:
#   name         up to 16 characters (the MAVLink param_id)
#   type         INT32 or REAL32 (INT32 travels bytewise encoded, as PX4 does)
#   default      the value, or
#   source       where the value already lives in the loaded parameter files: a dotted
#                path under vehicle, controller, plant (the Params bundle) or sitl
#                (params/sitl.yaml); [i] picks a list element, [*] stands for every
#                element of a list whose elements are equal (one value applied to all)
#   min, max     the accepted range (inclusive)
#   apply        immediate  takes effect when set
#                on_arm     takes effect at the next arming, never while armed
#                read_only  cannot be set
#                live       a value the vehicle keeps up to date (the FDI's estimates);
#                           settable only when the flight controller allows it
#   values       (INT32, optional) the accepted values and what they mean
#   below        (optional) another parameter this one must stay strictly below
#   unit         (optional)
#   description  one line
#
# Names that PX4 also has keep PX4's meaning, unit and encoding.

parameters:
  # ------------------------------------------------------------------ system
  - name: MAV_SYS_ID
    type: INT32
    source: sitl.system_id
    min: 1
    max: 255
    apply: read_only
    description: MAVLink system id of the vehicle (params/sitl.yaml vehicle.system_id)
  - name: FC_RATE_HZ
    type: INT32
    source: controller.rate_hz
    min: 50
    max: 2000
    apply: read_only
    unit: Hz
    description: Rate of the flight-control loop (params/controller.yaml rate_hz)
  - name: SYS_FAILURE_EN
    type: INT32
    default: 1
    min: 0
    max: 1
    values: {0: disabled, 1: enabled}
    apply: immediate
    description: >-
      Accept MAV_CMD_INJECT_FAILURE. PX4's default is 0; here it is 1 so that
      failure injection works out of the box in the simulator

  # ------------------------------------------------------------ commander
  - name: COM_DL_LOSS_T
    type: INT32
    default: 10
    min: 5
    max: 300
    apply: immediate
    unit: s
    description: GCS connection loss time (no GCS HEARTBEAT this long triggers NAV_DLL_ACT)
  - name: NAV_DLL_ACT
    type: INT32
    default: 0
    min: 0
    max: 3
    values: {0: disabled, 1: hold, 2: return, 3: land}
    apply: immediate
    description: Action on GCS connection loss (PX4 encoding)
  - name: COM_OF_LOSS_T
    type: REAL32
    default: 1.0
    min: 0.0
    max: 60.0
    apply: immediate
    unit: s
    description: Offboard connection loss time (no offboard setpoint this long triggers COM_OBL_RC_ACT)
  - name: COM_OBL_RC_ACT
    type: INT32
    default: 0
    min: 0
    max: 5
    values: {0: position hold, 3: return, 4: land, 5: hold}
    apply: immediate
    description: >-
      Action on offboard connection loss (PX4 encoding; PX4's 1 altitude and
      2 stabilized need sticks and are not offered)

  # ---------------------------------------------------------- navigation
  - name: MIS_TAKEOFF_ALT
    type: REAL32
    default: 2.5
    min: 0.0
    max: 100.0
    apply: immediate
    unit: m
    description: Takeoff altitude above home (MAVSDK's takeoff writes it before MAV_CMD_NAV_TAKEOFF)
  - name: MPC_XY_CRUISE
    type: REAL32
    default: 5.0
    min: 0.5
    max: 20.0
    apply: immediate
    unit: m/s
    description: Horizontal cruise speed in the autonomous modes
  - name: MPC_Z_VEL_MAX_UP
    type: REAL32
    default: 3.0
    min: 0.5
    max: 8.0
    apply: immediate
    unit: m/s
    description: Largest climb rate
  - name: MPC_Z_VEL_MAX_DN
    type: REAL32
    default: 1.0
    min: 0.5
    max: 4.0
    apply: immediate
    unit: m/s
    description: Largest descent rate
  - name: MPC_LAND_SPEED
    type: REAL32
    default: 0.7
    min: 0.2
    max: 3.0
    apply: immediate
    unit: m/s
    description: Descent rate of the final landing phase
  - name: RTL_RETURN_ALT
    type: REAL32
    default: 30.0
    min: 0.0
    max: 150.0
    apply: immediate
    unit: m
    description: Altitude above home at which the vehicle returns
  - name: MPC_TKO_SPEED
    type: REAL32
    default: 1.5
    min: 0.5
    max: 5.0
    apply: immediate
    unit: m/s
    description: Climb rate of a takeoff
  - name: MPC_ACC_HOR
    type: REAL32
    default: 1.0
    min: 0.5
    max: 10.0
    apply: immediate
    unit: m/s^2
    description: Acceleration and braking of the position demand along every leg
  - name: NAV_ACC_RAD
    type: REAL32
    default: 2.0
    min: 0.05
    max: 200.0
    apply: immediate
    unit: m
    description: Horizontal acceptance radius of a waypoint whose item gives none
  - name: NAV_MC_ALT_RAD
    type: REAL32
    default: 0.8
    min: 0.05
    max: 10.0
    apply: immediate
    unit: m
    description: Vertical acceptance radius of a waypoint
  - name: COM_DISARM_LAND
    type: REAL32
    default: 2.0
    min: 0.0
    max: 20.0
    apply: immediate
    unit: s
    description: Time after touchdown until the vehicle disarms
  - name: COM_DISARM_PRFLT
    type: REAL32
    default: 10.0
    min: 0.0
    max: 60.0
    apply: immediate
    unit: s
    description: Time armed on the ground without a takeoff until the vehicle disarms (0 never)
  - name: BAT_LOW_THR
    type: REAL32
    default: 0.15
    min: 0.12
    max: 0.5
    apply: immediate
    description: Remaining battery fraction that counts as low
  - name: BAT_CRIT_THR
    type: REAL32
    default: 0.07
    min: 0.05
    max: 0.5
    below: BAT_LOW_THR
    apply: immediate
    description: Remaining battery fraction that counts as critical
  - name: BAT_EMERGEN_THR
    type: REAL32
    default: 0.05
    min: 0.03
    max: 0.07
    below: BAT_CRIT_THR
    apply: immediate
    description: Remaining battery fraction that counts as an emergency
  - name: COM_LOW_BAT_ACT
    type: INT32
    default: 0
    min: 0
    max: 3
    values: {0: warning, 2: land at critical, 3: return at critical and land at emergency}
    apply: immediate
    description: Action on a low battery (PX4 encoding)
  - name: SIM_BAT_DRAIN
    type: REAL32
    default: 1800.0
    min: 10.0
    max: 36000.0
    apply: immediate
    unit: s
    description: >-
      Simulated battery: seconds to drain a full pack at hover power (all eight
      rotors at the hover speed; the power scales with the sum of the rotor speeds
      cubed). PX4's name; PX4 drains in this time whatever the vehicle does
  - name: SIM_BAT_MIN_PCT
    type: REAL32
    default: 50.0
    min: 0.0
    max: 100.0
    apply: immediate
    unit: "%"
    description: >-
      Simulated battery: the remaining battery (fraction of its energy) never goes
      below this (PX4's name, meaning and default, which keeps long simulations clear
      of battery failsafes; raising it above the present value recharges the pack to it)

  # ------------------------------------------- sliding-mode controller (on_arm)
  - name: SMC_RHO
    type: REAL32
    source: controller.sliding_mode.rho
    min: 0.0
    max: 100.0
    apply: on_arm
    description: Nonlinear modulation gain rho of the switching term (eq. 49)
  - name: SMC_DELTA
    type: REAL32
    source: controller.sliding_mode.delta
    min: 0.0001
    max: 1.0
    apply: on_arm
    description: Smoothing delta of s_a / (||s_a|| + delta) (eq. 49)
  - name: SMC_PHI_Z
    type: REAL32
    source: controller.sliding_mode.Phi_a_diag[0]
    min: -100.0
    max: -0.1
    apply: on_arm
    description: Reaching-law pole Phi_a of the altitude channel
  - name: SMC_PHI_R
    type: REAL32
    source: controller.sliding_mode.Phi_a_diag[1]
    min: -100.0
    max: -0.1
    apply: on_arm
    description: Reaching-law pole Phi_a of the roll channel
  - name: SMC_PHI_P
    type: REAL32
    source: controller.sliding_mode.Phi_a_diag[2]
    min: -100.0
    max: -0.1
    apply: on_arm
    description: Reaching-law pole Phi_a of the pitch channel
  - name: SMC_PHI_Y
    type: REAL32
    source: controller.sliding_mode.Phi_a_diag[3]
    min: -100.0
    max: -0.1
    apply: on_arm
    description: Reaching-law pole Phi_a of the yaw channel
  - name: SMC_GAMMA
    type: REAL32
    source: controller.sliding_mode.Gamma_diag[*]
    min: -100.0
    max: -0.1
    apply: on_arm
    description: Reference prefilter pole Gamma (eq. 45), applied to all four channels
  - name: SMC_Q1
    type: REAL32
    source: controller.sliding_mode.Q_diag[0]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on x_c1, the integral of the z tracking error
  - name: SMC_Q2
    type: REAL32
    source: controller.sliding_mode.Q_diag[1]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on x_c2, the integral of the phi tracking error
  - name: SMC_Q3
    type: REAL32
    source: controller.sliding_mode.Q_diag[2]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on x_c3, the integral of the theta tracking error
  - name: SMC_Q4
    type: REAL32
    source: controller.sliding_mode.Q_diag[3]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on x_c4, the integral of the psi tracking error
  - name: SMC_Q5
    type: REAL32
    source: controller.sliding_mode.Q_diag[4]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on z
  - name: SMC_Q6
    type: REAL32
    source: controller.sliding_mode.Q_diag[5]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on phi
  - name: SMC_Q7
    type: REAL32
    source: controller.sliding_mode.Q_diag[6]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on theta
  - name: SMC_Q8
    type: REAL32
    source: controller.sliding_mode.Q_diag[7]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on psi
  - name: SMC_Q9
    type: REAL32
    source: controller.sliding_mode.Q_diag[8]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on z_dot
  - name: SMC_Q10
    type: REAL32
    source: controller.sliding_mode.Q_diag[9]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on p
  - name: SMC_Q11
    type: REAL32
    source: controller.sliding_mode.Q_diag[10]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on q
  - name: SMC_Q12
    type: REAL32
    source: controller.sliding_mode.Q_diag[11]
    min: 0.001
    max: 100000.0
    apply: on_arm
    description: Sliding-surface weight Q on r

  # -------------------------------------------------- position loop (on_arm)
  - name: POS_KP_X
    type: REAL32
    source: controller.position.kp[0]
    min: 0.0
    max: 20.0
    apply: on_arm
    description: Proportional gain of the x position loop (tilt per metre of error)
  - name: POS_KP_Y
    type: REAL32
    source: controller.position.kp[1]
    min: 0.0
    max: 20.0
    apply: on_arm
    description: Proportional gain of the y position loop (tilt per metre of error)
  - name: POS_KD_X
    type: REAL32
    source: controller.position.kd[0]
    min: 0.0
    max: 50.0
    apply: on_arm
    description: Derivative gain of the x position loop (tilt per m/s)
  - name: POS_KD_Y
    type: REAL32
    source: controller.position.kd[1]
    min: 0.0
    max: 50.0
    apply: on_arm
    description: Derivative gain of the y position loop (tilt per m/s)
  - name: POS_TILT_MAX
    type: REAL32
    source: controller.position.tilt_limit_deg
    min: 5.0
    max: 60.0
    apply: on_arm
    unit: deg
    description: Largest roll and pitch demand of the position loop

  # ------------------------------------------------ allocation and FDI (on_arm)
  - name: CA_MIN_EIG
    type: REAL32
    source: controller.allocation.min_relative_eigenvalue
    min: 0.000001
    max: 0.5
    apply: on_arm
    description: >-
      Allocation guard: smallest eigenvalue of B2 W^2 B2^T, relative to the
      healthy one, below which the allocator gives up yaw (then roll and pitch)
  - name: FDI_DEG_BELOW
    type: REAL32
    source: controller.fdi.degraded_below
    min: 0.1
    max: 0.99
    apply: on_arm
    description: A rotor whose effectiveness estimate is below this is reported degraded
  - name: FDI_FAIL_BELOW
    type: REAL32
    source: controller.fdi.failed_below
    min: 0.0
    max: 0.5
    below: FDI_DEG_BELOW
    apply: on_arm
    description: A rotor whose effectiveness estimate is at or below this is reported failed
  - name: FDI_MODE
    type: INT32
    default: 1
    min: 0
    max: 2
    values: {0: "off (every rotor taken as healthy)", 1: estimate, 2: "manual (FDI_W1..8)"}
    apply: immediate
    description: Where the allocation's effectiveness W comes from; a change resets the FDI
  - name: FDI_RESET
    type: INT32
    default: 0
    min: 0
    max: 1
    apply: immediate
    description: Write 1 to reset the FDI (every rotor healthy); reads back 0
  - name: FDI_W1
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 1 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W2
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 2 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W3
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 3 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W4
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 4 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W5
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 5 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W6
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 6 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W7
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 7 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: FDI_W8
    type: REAL32
    default: 1.0
    min: 0.0
    max: 1.0
    apply: live
    description: Effectiveness of rotor 8 the allocation uses (live estimate; settable when FDI_MODE is 2)
  - name: SYS_FAIL_SLOW_W
    type: REAL32
    default: 0.5
    min: 0.0
    max: 1.0
    apply: immediate
    description: >-
      Remaining effectiveness of a rotor failed as SLOW by MAV_CMD_INJECT_FAILURE when
      its param4 is unset (NaN; MAVSDK's failure plugin sends no value)

  # ------------------------------------------------------ limits (immediate)
  - name: LOST_TILT_DEG
    type: REAL32
    source: controller.limits.lost_tilt_deg
    min: 10.0
    max: 180.0
    apply: immediate
    unit: deg
    description: The vehicle counts as lost beyond this tilt
  - name: LOST_ALT_ERR
    type: REAL32
    source: controller.limits.lost_altitude_error_m
    min: 0.5
    max: 100.0
    apply: immediate
    unit: m
    description: The vehicle counts as lost beyond this altitude error
