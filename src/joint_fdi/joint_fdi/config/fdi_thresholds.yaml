# FDI thresholds: margin x the largest |residual| over the fault-free runs listed,
# plus the model_tolerances terms per sample. Regenerate: the command in
# calibrated_from (fdi_calibrate <fault-free bags or simulated runs> --out <file>)
fdi_thresholds:
  margin: 1.5
  calibrated_from:
  - 'command: fdi_calibrate --simulate --seeds 0-4 --trajectories thesis,prototype
    --duration-s 8 --loads 0,5 --variants full,prototype,full_no_trace --margin 1.5
    --out src/joint_fdi/joint_fdi/config/fdi_thresholds.yaml'
  - sim:thesis:seed=0:load=0Nm:8s:full
  - sim:thesis:seed=0:load=0Nm:8s:prototype
  - sim:thesis:seed=0:load=0Nm:8s:full_no_trace
  - sim:thesis:seed=0:load=5Nm:8s:full
  - sim:thesis:seed=0:load=5Nm:8s:prototype
  - sim:thesis:seed=0:load=5Nm:8s:full_no_trace
  - sim:prototype:seed=0:load=0Nm:8s:full
  - sim:prototype:seed=0:load=0Nm:8s:prototype
  - sim:prototype:seed=0:load=0Nm:8s:full_no_trace
  - sim:prototype:seed=0:load=5Nm:8s:full
  - sim:prototype:seed=0:load=5Nm:8s:prototype
  - sim:prototype:seed=0:load=5Nm:8s:full_no_trace
  - sim:thesis:seed=1:load=0Nm:8s:full
  - sim:thesis:seed=1:load=0Nm:8s:prototype
  - sim:thesis:seed=1:load=0Nm:8s:full_no_trace
  - sim:thesis:seed=1:load=5Nm:8s:full
  - sim:thesis:seed=1:load=5Nm:8s:prototype
  - sim:thesis:seed=1:load=5Nm:8s:full_no_trace
  - sim:prototype:seed=1:load=0Nm:8s:full
  - sim:prototype:seed=1:load=0Nm:8s:prototype
  - sim:prototype:seed=1:load=0Nm:8s:full_no_trace
  - sim:prototype:seed=1:load=5Nm:8s:full
  - sim:prototype:seed=1:load=5Nm:8s:prototype
  - sim:prototype:seed=1:load=5Nm:8s:full_no_trace
  - sim:thesis:seed=2:load=0Nm:8s:full
  - sim:thesis:seed=2:load=0Nm:8s:prototype
  - sim:thesis:seed=2:load=0Nm:8s:full_no_trace
  - sim:thesis:seed=2:load=5Nm:8s:full
  - sim:thesis:seed=2:load=5Nm:8s:prototype
  - sim:thesis:seed=2:load=5Nm:8s:full_no_trace
  - sim:prototype:seed=2:load=0Nm:8s:full
  - sim:prototype:seed=2:load=0Nm:8s:prototype
  - sim:prototype:seed=2:load=0Nm:8s:full_no_trace
  - sim:prototype:seed=2:load=5Nm:8s:full
  - sim:prototype:seed=2:load=5Nm:8s:prototype
  - sim:prototype:seed=2:load=5Nm:8s:full_no_trace
  - sim:thesis:seed=3:load=0Nm:8s:full
  - sim:thesis:seed=3:load=0Nm:8s:prototype
  - sim:thesis:seed=3:load=0Nm:8s:full_no_trace
  - sim:thesis:seed=3:load=5Nm:8s:full
  - sim:thesis:seed=3:load=5Nm:8s:prototype
  - sim:thesis:seed=3:load=5Nm:8s:full_no_trace
  - sim:prototype:seed=3:load=0Nm:8s:full
  - sim:prototype:seed=3:load=0Nm:8s:prototype
  - sim:prototype:seed=3:load=0Nm:8s:full_no_trace
  - sim:prototype:seed=3:load=5Nm:8s:full
  - sim:prototype:seed=3:load=5Nm:8s:prototype
  - sim:prototype:seed=3:load=5Nm:8s:full_no_trace
  - sim:thesis:seed=4:load=0Nm:8s:full
  - sim:thesis:seed=4:load=0Nm:8s:prototype
  - sim:thesis:seed=4:load=0Nm:8s:full_no_trace
  - sim:thesis:seed=4:load=5Nm:8s:full
  - sim:thesis:seed=4:load=5Nm:8s:prototype
  - sim:thesis:seed=4:load=5Nm:8s:full_no_trace
  - sim:prototype:seed=4:load=0Nm:8s:full
  - sim:prototype:seed=4:load=0Nm:8s:prototype
  - sim:prototype:seed=4:load=0Nm:8s:full_no_trace
  - sim:prototype:seed=4:load=5Nm:8s:full
  - sim:prototype:seed=4:load=5Nm:8s:prototype
  - sim:prototype:seed=4:load=5Nm:8s:full_no_trace
  operating_point:
  - '|dq^| (rad/s)'
  - '|ddq^| (rad/s^2)'
  - '|tau_J| (N m)'
  - '|dtheta_m/N| (rad/s)'
  - near rest (-)
  model_tolerances:
    source: declared (issue 13 envelope)
    parameters:
      stiffness:
        fields:
        - stiffness_nm_per_rad
        relative:
        - -0.1
        - 0.1
        doc: link stiffness a1 (the nonlinear terms kept)
      link_inertia:
        fields:
        - link_inertia_kgm2
        relative:
        - -0.15
        - 0.15
      motor_inertia:
        fields:
        - motor_inertia_kgm2
        relative:
        - -0.1
        - 0.1
      damping:
        fields:
        - damping_nms_per_rad
        relative:
        - -0.3
        - 0.5
        doc: x0.7 .. x1.5
      winding_resistance:
        fields:
        - resistance_ohm
        relative:
        - 0.0
        - 0.25
        drifts: true
        doc: a warm winding (copper +0.39 %/K, up to about +65 K)
      magnet_constant:
        fields:
        - torque_constant_nm_per_a
        - bemf_constant_vs_per_rad
        relative:
        - -0.05
        - 0.02
        drifts: true
        doc: one magnet flux for both constants (a warm magnet loses some)
      gravity:
        fields:
        - gravity_mass_length_kgm
        relative:
        - -0.2
        - 0.2
        doc: m l_c (payload, cabling)
      bus_voltage:
        fields:
        - bus_voltage_v
        absolute:
        - 42.0
        - 54.0
        drifts: true
        doc: a 48 V battery bus between empty and full (V)
      torque_sensor_offset:
        input: tau_j
        offset:
        - -0.1
        - 0.1
        drifts: true
        doc: joint-torque sensor zero (N m)
      lost_motion:
        input: q
        hysteresis:
        - -0.00015
        - 0.00015
        relaxation_rad: 0.00025
        doc: 'the FDI''s spring has no hysteresis or backlash: at a given torque and
          motor angle the link angle lies within this band (rad), on the side the
          deflection last moved to, turning over relaxation_rad of deflection (the
          reference joint: hysteresis torque A/alpha = 4.5 N m over K = 30200 N m/rad,
          1/alpha = 2.5e-4 rad)'
      link_friction:
        fields:
        - link_coulomb_friction_nm
        - link_viscous_friction_nms_per_rad
        relative:
        - -0.3
        - 0.5
        drifts: true
        doc: link bearing friction x0.7 .. x1.5 around the model's (a bearing warms
          up, its grease ages)
      motor_friction:
        friction:
        - -0.3
        - 0.5
        level_nm: 0.09
        drifts: true
        doc: 'motor Coulomb/static friction x0.7 .. x1.5 around the level the friction
          observer finds on the reference joint (0.09 N m at the motor while it moves);
          no model field: the friction observers estimate the friction, the tolerance
          widens the parity equations by their observers'' response to a change of
          that level'
  residuals:
    lim_i1:
      threshold: 2.30712890625
      unit: A
      fault_free_max: 1.5380859375
    lim_i2:
      threshold: 2.30712890625
      unit: A
      fault_free_max: 1.5380859375
    lim_i3:
      threshold: 2.3291015625
      unit: A
      fault_free_max: 1.552734375
    lim_i_q:
      threshold: 1.36304732172406
      unit: A
      fault_free_max: 0.9086982144827066
    lim_tau_j:
      threshold: 26.751708984375
      unit: N m
      fault_free_max: 17.83447265625
    lim_dq:
      threshold: 1.0219380207664304
      unit: rad/s
      fault_free_max: 0.6812920138442868
    lim_dtheta_m:
      threshold: 158.47183441948863
      unit: rad/s
      fault_free_max: 105.64788961299243
    lim_i_sum:
      threshold: 0.37353515625
      unit: A
      fault_free_max: 0.2490234375
    est_k:
      threshold: 4.367260185525819e+17
      unit: N m/rad
      fault_free_max: 2.911506790350546e+17
    est_n:
      threshold: 774.5517849850937
      unit: '-'
      fault_free_max: 516.3678566567291
    est_k_rls:
      threshold: 30473.12505281142
      unit: N m/rad
      fault_free_max: 20315.41670187428
      dynamic:
        base: 26864.899787318827
        slopes:
        - 0.0
        - 0.0
        - 0.0
        - 13296.748711940734
        - 91.55369737026253
    est_n_rls:
      threshold: 0.058839627557605134
      unit: '-'
      fault_free_max: 0.03922641837173676
      dynamic:
        base: 0.05619107188640145
        slopes:
        - 0.002307902396883116
        - 0.0018165547997021341
        - 0.0
        - 0.0
        - 0.0008076985576202813
    obs_tau_d:
      threshold: 0.36135609197840424
      unit: N m
      fault_free_max: 0.24090406131893616
      dynamic:
        base: 0.16553579423035525
        slopes:
        - 0.0
        - 0.154024944693866
        - 0.0018285053801432175
        - 0.0
        - 0.18179429160926458
    obs_tau_m:
      threshold: 0.2790139415826141
      unit: N m
      fault_free_max: 0.1860092943884094
      dynamic:
        base: 0.21251743802727646
        slopes:
        - 0.0
        - 0.02336331476805456
        - 0.005868389139127563
        - 0.0
        - 0.0
    obs_tau_f:
      threshold: 0.1810560419522528
      unit: N m
      fault_free_max: 0.12070402796816854
      dynamic:
        base: 0.12149545164299685
        slopes:
        - 0.0
        - 0.002460185963126609
        - 0.00011952656604919559
        - 0.08907361170967776
        - 0.023882214499548773
    obs_tau_ext:
      threshold: 10.729546438365631
      unit: N m
      fault_free_max: 7.153030958910421
      dynamic:
        base: 8.53635552708125
        slopes:
        - 0.0
        - 1.21660177204057
        - 0.0
        - 0.0
        - 2.9496647750414615
    obs_tau_cmd:
      threshold: 0.008427226668951626
      unit: N m
      fault_free_max: 0.0056181511126344175
      dynamic:
        base: 0.005356361393310543
        slopes:
        - 0.0
        - 0.0002119256406000743
        - 0.0
        - 0.0
        - 0.0031506208306390036
    obs_q:
      threshold: 0.00042540892750601855
      unit: rad
      fault_free_max: 0.00028360595167067904
      dynamic:
        base: 0.00034371543607180423
        slopes:
        - 0.0
        - 7.166677273721878e-05
        - 0.0
        - 0.0
        - 0.0
    obs_i1:
      threshold: 0.31833594673284327
      unit: A
      fault_free_max: 0.21222396448856218
      threshold_no_trace: 3.001144140991096
      dynamic:
        base: 0.2541988733427659
        slopes:
        - 0.08660770864690223
        - 0.05866154616876873
        - 0.0
        - 0.0
        - 0.0
    obs_i2:
      threshold: 0.3031560666033589
      unit: A
      fault_free_max: 0.20210404440223928
      threshold_no_trace: 2.981616371728266
      dynamic:
        base: 0.2704739141140762
        slopes:
        - 0.11649426059668593
        - 0.0
        - 0.0
        - 0.0
        - 0.0
    obs_i3:
      threshold: 0.31765900148951576
      unit: A
      fault_free_max: 0.21177266765967717
      threshold_no_trace: 2.981564858816131
      dynamic:
        base: 0.21474240714142356
        slopes:
        - 0.0
        - 0.0
        - 0.001113229140889493
        - 0.3433428062839945
        - 0.04812465495915881
    par_none:
      threshold: 0.07902738117544858
      unit: N m
      fault_free_max: 0.05268492078363239
      dynamic:
        base: 0.0065659053976115335
        slopes:
        - 0.0
        - 0.013655809509699579
        - 0.0
        - 0.0
        - 0.07275046863745063
    par_iso_i1:
      threshold: 0.08013788057415698
      unit: N m
      fault_free_max: 0.053425253716104654
      dynamic:
        base: 0.008074450149870717
        slopes:
        - 0.0
        - 0.012789240404560117
        - 0.0
        - 0.0
        - 0.07248930175507742
    par_iso_i2:
      threshold: 0.08057586129051067
      unit: N m
      fault_free_max: 0.053717240860340444
      dynamic:
        base: 0.007922112690546004
        slopes:
        - 0.0
        - 0.012368162309280378
        - 0.0
        - 0.0
        - 0.07282211864941526
    par_iso_i3:
      threshold: 0.07949470347431792
      unit: N m
      fault_free_max: 0.05299646898287862
      dynamic:
        base: 0.007127714970006244
        slopes:
        - 0.0
        - 0.01375406259776435
        - 4.7139499613490726e-05
        - 0.0
        - 0.07221810636246923
    par_iso_q:
      threshold: 0.07902513764894416
      unit: N m
      fault_free_max: 0.052683425099296105
      dynamic:
        base: 0.006708869763483352
        slopes:
        - 0.0
        - 0.01333068377365104
        - 0.0
        - 0.0
        - 0.07259866355297678
    par_iso_theta_m:
      threshold: 0.19669207058559351
      unit: N m
      fault_free_max: 0.13112804705706235
      dynamic:
        base: 0.13550231731103754
        slopes:
        - 0.0
        - 0.09382321531355844
        - 0.0007042289324054513
        - 0.0
        - 0.011893171914100836
    par_iso_tau_j:
      threshold: 0.07934301714725203
      unit: N m
      fault_free_max: 0.05289534476483469
      dynamic:
        base: 1.5e-12
        slopes:
        - 0.0
        - 0.025532007386734897
        - 0.0009166408663649219
        - 0.015029157496958222
        - 0.08255840135815415
    lim_u_dc:
      threshold: 0.12744140625
      unit: V
      fault_free_max: 0.0849609375
    obs_momentum:
      threshold: 9.14731065988837
      unit: N m
      fault_free_max: 6.098207106592247
      dynamic:
        base: 7.682058837157159
        slopes:
        - 0.0
        - 0.9736212166330267
        - 0.0
        - 0.0
        - 1.4387819726385696
    chg_obs_momentum:
      threshold: 2.0693220829630308
      unit: N m
      fault_free_max: 1.3795480553086872
      dynamic:
        base: 0.7977818378688247
        slopes:
        - 0.0
        - 0.7853404322296988
        - 0.0
        - 0.0
        - 1.266609081772563
    est_u_dc:
      threshold: 0.12744140625
      unit: V
      fault_free_max: 0.0
    est_u_bus:
      threshold: 0.12744140625
      unit: V
      fault_free_max: 0.0
    cusum_obs_q:
      threshold: 531.3972022729472
      unit: '-'
      fault_free_max: 354.26480151529813
    cusum_obs_tau_ext:
      threshold: 3288.4087511758407
      unit: '-'
      fault_free_max: 2192.272500783894
    cusum_obs_momentum:
      threshold: 4069.2034289116036
      unit: '-'
      fault_free_max: 2712.802285941069
    cusum_obs_tau_cmd:
      threshold: 22.095609328530273
      unit: '-'
      fault_free_max: 14.730406219020182
    cusum_obs_i1:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.8275897400763805
    cusum_obs_i2:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6367222487352683
    cusum_obs_i3:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6521483428553292
    cusum_par_none:
      threshold: 32.03337077592812
      unit: '-'
      fault_free_max: 21.35558051728541
    cusum_par_iso_q:
      threshold: 32.17553653778145
      unit: '-'
      fault_free_max: 21.450357691854297
    cusum_par_iso_theta_m:
      threshold: 3.7121725223476374
      unit: '-'
      fault_free_max: 2.4747816815650916
    cusum_par_iso_tau_j:
      threshold: 30.50843470351275
      unit: '-'
      fault_free_max: 20.3389564690085
    cusum_lim_i_sum:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.42647058823529416
    cusum_lim_u_dc:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6063218390804597
    cusum_est_n_rls:
      threshold: 2218.415739345965
      unit: '-'
      fault_free_max: 1478.9438262306433
    glr_obs_q:
      threshold: 19.870856577437177
      unit: '-'
      fault_free_max: 13.247237718291451
    glr_obs_tau_ext:
      threshold: 32.36976683826976
      unit: '-'
      fault_free_max: 21.579844558846506
    glr_obs_momentum:
      threshold: 39.91824706113666
      unit: '-'
      fault_free_max: 26.61216470742444
    glr_obs_tau_cmd:
      threshold: 9.901662906612858
      unit: '-'
      fault_free_max: 6.601108604408572
    glr_obs_i1:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.41751053225405643
    glr_obs_i2:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.2974767433835668
    glr_obs_i3:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.33779171561598437
    glr_par_none:
      threshold: 14.732407678665982
      unit: '-'
      fault_free_max: 9.821605119110655
    glr_par_iso_q:
      threshold: 14.904547325805257
      unit: '-'
      fault_free_max: 9.936364883870171
    glr_par_iso_theta_m:
      threshold: 3.701233760957314
      unit: '-'
      fault_free_max: 2.4674891739715425
    glr_par_iso_tau_j:
      threshold: 14.345535776313325
      unit: '-'
      fault_free_max: 9.563690517542216
    glr_lim_i_sum:
      threshold: 1.9567834486736917
      unit: '-'
      fault_free_max: 1.3045222991157945
    glr_lim_u_dc:
      threshold: 2.5249238258025195
      unit: '-'
      fault_free_max: 1.683282550535013
    glr_est_n_rls:
      threshold: 42.6220570973836
      unit: '-'
      fault_free_max: 28.41470473158907
    spec_pos_amp:
      threshold: 0.00616859353895743
      unit: N m
      fault_free_max: 0.004112395692638287
    spec_dir_amp:
      threshold: 0.0064512247415860514
      unit: N m
      fault_free_max: 0.004300816494390701
    sig_noise_tau_j:
      threshold: 0.5980008309949347
      unit: '-'
      fault_free_max: 0.39866722066328986
    sig_noise_u_dc:
      threshold: 0.766061234594744
      unit: '-'
      fault_free_max: 0.5107074897298293
    sig_jump_tau_j:
      threshold: 6.361115593054498
      unit: '-'
      fault_free_max: 4.2407437287029985
    sig_jump_u_dc:
      threshold: 7.095672746137071
      unit: '-'
      fault_free_max: 4.730448497424714
