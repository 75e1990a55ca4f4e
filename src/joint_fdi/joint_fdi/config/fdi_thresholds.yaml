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
        base: 26864.87069128612
        slopes:
        - 0.0
        - 0.0
        - 0.0
        - 13296.856199380509
        - 84.75285847969931
    est_n_rls:
      threshold: 0.058839627557605134
      unit: '-'
      fault_free_max: 0.03922641837173676
      dynamic:
        base: 0.055926732471474845
        slopes:
        - 0.0020262097043815598
        - 0.002187955682707771
        - 0.0
        - 0.0
        - 0.0010331982318259332
    obs_tau_d:
      threshold: 0.36135609197840424
      unit: N m
      fault_free_max: 0.24090406131893616
      dynamic:
        base: 0.07857544325104202
        slopes:
        - 0.19692885175037933
        - 0.22549150825318143
        - 0.0
        - 0.0
        - 0.18688167148091506
    obs_tau_m:
      threshold: 0.2790139415826141
      unit: N m
      fault_free_max: 0.1860092943884094
      dynamic:
        base: 0.17405856486150376
        slopes:
        - 0.0
        - 0.027140150859848812
        - 0.009441314520291049
        - 0.0
        - 0.0341879515437583
    obs_tau_f:
      threshold: 0.1810560419522528
      unit: N m
      fault_free_max: 0.12070402796816854
      dynamic:
        base: 0.12164300135629758
        slopes:
        - 0.08834049337066126
        - 0.0024040206646601748
        - 9.900282119488236e-05
        - 0.0
        - 0.022531011227399273
    obs_tau_ext:
      threshold: 10.729546438365631
      unit: N m
      fault_free_max: 7.153030958910421
      dynamic:
        base: 8.053129667493552
        slopes:
        - 0.0
        - 0.8251633817140327
        - 0.0
        - 0.0
        - 3.6213636907702442
    obs_tau_cmd:
      threshold: 0.008427226668951626
      unit: N m
      fault_free_max: 0.0056181511126344175
      dynamic:
        base: 0.00410209079143479
        slopes:
        - 0.0
        - 0.0
        - 0.0
        - 0.004764590163157569
        - 0.004489150604825858
    obs_q:
      threshold: 0.00042540892750601855
      unit: rad
      fault_free_max: 0.00028360595167067904
      dynamic:
        base: 0.0003216133760183651
        slopes:
        - 0.0
        - 0.0001041390518896215
        - 0.0
        - 0.0
        - 0.0
    obs_i1:
      threshold: 0.31833594673284327
      unit: A
      fault_free_max: 0.21222396448856218
      threshold_no_trace: 3.001144140991096
      dynamic:
        base: 0.2528862692802202
        slopes:
        - 0.09106516092690248
        - 0.059444475554219806
        - 0.0
        - 0.0
        - 0.0
    obs_i2:
      threshold: 0.3031560666033589
      unit: A
      fault_free_max: 0.20210404440223928
      threshold_no_trace: 2.981616371728266
      dynamic:
        base: 0.2704739036139841
        slopes:
        - 0.11649430614852406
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
        base: 0.21411268887414986
        slopes:
        - 0.0
        - 0.0
        - 0.0011323268741687304
        - 0.34530481097005317
        - 0.04865407377543377
    par_none:
      threshold: 0.07902738117544858
      unit: N m
      fault_free_max: 0.05268492078363239
      dynamic:
        base: 0.0077000551624292635
        slopes:
        - 0.0005847125179626027
        - 0.0009514983404998933
        - 3.221171901587756e-05
        - 0.0
        - 0.07155531813333035
    par_iso_i1:
      threshold: 0.08013788057415698
      unit: N m
      fault_free_max: 0.053425253716104654
      dynamic:
        base: 0.00955398419811485
        slopes:
        - 0.0
        - 0.0002742318136974291
        - 0.0
        - 0.0
        - 0.07130451845620922
    par_iso_i2:
      threshold: 0.08057586129051067
      unit: N m
      fault_free_max: 0.053717240860340444
      dynamic:
        base: 0.00983566097533032
        slopes:
        - 0.0
        - 0.0007896081773120513
        - 0.0
        - 0.0
        - 0.07132819194038158
    par_iso_i3:
      threshold: 0.07949470347431792
      unit: N m
      fault_free_max: 0.05299646898287862
      dynamic:
        base: 0.008696057421039016
        slopes:
        - 0.0
        - 0.0011646090670726673
        - 0.0
        - 0.0
        - 0.07135065056537031
    par_iso_q:
      threshold: 0.07902513764894416
      unit: N m
      fault_free_max: 0.052683425099296105
      dynamic:
        base: 0.007215430386143853
        slopes:
        - 0.003560009046748116
        - 0.000854988145401168
        - 0.0
        - 0.0
        - 0.07228363957542641
    par_iso_theta_m:
      threshold: 0.19669207058559351
      unit: N m
      fault_free_max: 0.13112804705706235
      dynamic:
        base: 0.11302121747743862
        slopes:
        - 0.019269105411474675
        - 0.12844190327707886
        - 0.0
        - 0.0
        - 0.0
    par_iso_tau_j:
      threshold: 0.07934301714725203
      unit: N m
      fault_free_max: 0.05289534476483469
      dynamic:
        base: 0.005028630212891934
        slopes:
        - 0.0
        - 0.015086513179640857
        - 0.0012050988984032532
        - 0.0
        - 0.0702219974509474
    lim_u_dc:
      threshold: 0.12744140625
      unit: V
      fault_free_max: 0.0849609375
    obs_momentum:
      threshold: 9.14731065988837
      unit: N m
      fault_free_max: 6.098207106592247
      dynamic:
        base: 7.793406713741392
        slopes:
        - 0.0
        - 0.6783556309259133
        - 0.0
        - 0.0
        - 1.2394292430356322
    chg_obs_momentum:
      threshold: 2.0693220829630308
      unit: N m
      fault_free_max: 1.3795480553086872
      dynamic:
        base: 0.627691527676447
        slopes:
        - 0.0
        - 0.9974259854568626
        - 0.0
        - 0.0
        - 1.4151486660217771
    cusum_obs_q:
      threshold: 619.7350325936275
      unit: '-'
      fault_free_max: 413.15668839575164
    cusum_obs_tau_ext:
      threshold: 3717.3008264753344
      unit: '-'
      fault_free_max: 2478.2005509835562
    cusum_obs_momentum:
      threshold: 4090.300877904203
      unit: '-'
      fault_free_max: 2726.8672519361353
    cusum_obs_tau_cmd:
      threshold: 21.98117582074516
      unit: '-'
      fault_free_max: 14.654117213830107
    cusum_obs_i1:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.7770867793589913
    cusum_obs_i2:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6367222487352683
    cusum_obs_i3:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6521500472528462
    cusum_par_none:
      threshold: 34.26891917715467
      unit: '-'
      fault_free_max: 22.845946118103114
    cusum_par_iso_q:
      threshold: 37.04882192635935
      unit: '-'
      fault_free_max: 24.6992146175729
    cusum_par_iso_theta_m:
      threshold: 8.215746638078974
      unit: '-'
      fault_free_max: 5.477164425385983
    cusum_par_iso_tau_j:
      threshold: 30.428566015731725
      unit: '-'
      fault_free_max: 20.285710677154484
    cusum_lim_i_sum:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.42647058823529416
    cusum_lim_u_dc:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6063218390804597
    cusum_est_n_rls:
      threshold: 2217.7703304831684
      unit: '-'
      fault_free_max: 1478.5135536554455
    glr_obs_q:
      threshold: 19.85557529746987
      unit: '-'
      fault_free_max: 13.237050198313245
    glr_obs_tau_ext:
      threshold: 36.47822901543437
      unit: '-'
      fault_free_max: 24.318819343622916
    glr_obs_momentum:
      threshold: 38.8930621094767
      unit: '-'
      fault_free_max: 25.928708072984467
    glr_obs_tau_cmd:
      threshold: 9.83243383219809
      unit: '-'
      fault_free_max: 6.55495588813206
    glr_obs_i1:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.394754677671564
    glr_obs_i2:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.2974767433835668
    glr_obs_i3:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.3386518818284335
    glr_par_none:
      threshold: 17.07209791621614
      unit: '-'
      fault_free_max: 11.381398610810761
    glr_par_iso_q:
      threshold: 17.45962958391662
      unit: '-'
      fault_free_max: 11.639753055944412
    glr_par_iso_theta_m:
      threshold: 5.1370822559385125
      unit: '-'
      fault_free_max: 3.424721503959008
    glr_par_iso_tau_j:
      threshold: 14.379555471130402
      unit: '-'
      fault_free_max: 9.586370314086935
    glr_lim_i_sum:
      threshold: 1.9567834486736917
      unit: '-'
      fault_free_max: 1.3045222991157945
    glr_lim_u_dc:
      threshold: 2.5249238258025195
      unit: '-'
      fault_free_max: 1.683282550535013
    glr_est_n_rls:
      threshold: 42.61678339532837
      unit: '-'
      fault_free_max: 28.411188930218913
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
      threshold: 7.220282414353505
      unit: '-'
      fault_free_max: 4.813521609569004
    sig_jump_u_dc:
      threshold: 6.420617128917977
      unit: '-'
      fault_free_max: 4.280411419278651
