# FDI thresholds: margin x the largest |residual| over the fault-free runs listed.
# Regenerate with: fdi_calibrate <fault-free bags or simulated runs> --out <file>
fdi_thresholds:
  margin: 1.5
  calibrated_from:
  - 'command: fdi_calibrate --simulate --seeds 0-4 --trajectories thesis,prototype
    --duration-s 8 --loads 0,5 --variants full,prototype,full_no_trace --margin 1.5'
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
      threshold: 42171.119279171166
      unit: N m/rad
      fault_free_max: 28114.07951944744
      dynamic:
        base: 31646.80261844556
        slopes:
        - 0.0
        - 5789.160890561454
        - 140.1602686844383
        - 6216.272450012636
        - 0.0
    est_n_rls:
      threshold: 0.7355669179579252
      unit: '-'
      fault_free_max: 0.49037794530528345
      dynamic:
        base: 0.0782397052568599
        slopes:
        - 0.0
        - 0.7872061032837953
        - 0.0
        - 0.04329003894476386
        - 0.05984053673810769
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
        base: 0.1969610236167051
        slopes:
        - 0.0
        - 0.028352930310221534
        - 0.007228140008349832
        - 0.0
        - 0.0
    obs_tau_f:
      threshold: 0.1810560419522528
      unit: N m
      fault_free_max: 0.12070402796816854
      dynamic:
        base: 0.12209000902344339
        slopes:
        - 0.025981092854337834
        - 0.00163716699718704
        - 8.851649717660055e-05
        - 0.06259533526151174
        - 0.023460289372312267
    obs_tau_ext:
      threshold: 10.880528354208584
      unit: N m
      fault_free_max: 7.253685569472389
      dynamic:
        base: 10.432309684197435
        slopes:
        - 0.0
        - 0.6459265514289733
        - 0.0
        - 0.0
        - 0.0
    obs_tau_cmd:
      threshold: 0.008427226668951626
      unit: N m
      fault_free_max: 0.0056181511126344175
      dynamic:
        base: 0.005357047317898912
        slopes:
        - 0.0
        - 0.00020798251828127746
        - 0.0
        - 0.0
        - 0.0031496137471292117
    obs_q:
      threshold: 0.00042540892750601855
      unit: rad
      fault_free_max: 0.00028360595167067904
      dynamic:
        base: 0.0003437154360718043
        slopes:
        - 0.0
        - 7.16667727371575e-05
        - 0.0
        - 0.0
        - 0.0
    obs_i1:
      threshold: 0.31833594673284327
      unit: A
      fault_free_max: 0.21222396448856218
      threshold_no_trace: 3.001144140991096
      dynamic:
        base: 0.2541988733427658
        slopes:
        - 0.08660770864690367
        - 0.05866154616876877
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
        - 0.1164942605967204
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
        base: 0.21474240714142362
        slopes:
        - 0.0
        - 0.0
        - 0.001113229140889483
        - 0.3433428062839945
        - 0.048124654959158936
    par_none:
      threshold: 0.07902738117544858
      unit: N m
      fault_free_max: 0.05268492078363239
      dynamic:
        base: 0.006680804529939239
        slopes:
        - 0.0
        - 0.011144347532450825
        - 0.0
        - 0.0
        - 0.072677937733016
    par_iso_i1:
      threshold: 0.08013788057415697
      unit: N m
      fault_free_max: 0.05342525371610464
      dynamic:
        base: 0.008346008591920456
        slopes:
        - 0.0
        - 0.010184452404042742
        - 0.0
        - 0.0
        - 0.07228011338595453
    par_iso_i2:
      threshold: 0.08057586129051067
      unit: N m
      fault_free_max: 0.053717240860340444
      dynamic:
        base: 0.008038945864191084
        slopes:
        - 0.0
        - 0.010323162723781634
        - 0.0
        - 0.0
        - 0.07278316359573482
    par_iso_i3:
      threshold: 0.07949470347431795
      unit: N m
      fault_free_max: 0.05299646898287863
      dynamic:
        base: 0.007223829203937388
        slopes:
        - 0.0
        - 0.011090130960246575
        - 4.153040851903084e-05
        - 0.0
        - 0.07224035358432142
    par_iso_q:
      threshold: 0.07902513764894412
      unit: N m
      fault_free_max: 0.05268342509929608
      dynamic:
        base: 0.006735134027536676
        slopes:
        - 0.0
        - 0.010858047652007142
        - 0.0
        - 0.0
        - 0.07261493044137729
    par_iso_theta_m:
      threshold: 0.19669207058559268
      unit: N m
      fault_free_max: 0.1311280470570618
      dynamic:
        base: 0.13550231731106702
        slopes:
        - 0.0
        - 0.0938232153135137
        - 0.0007042289324042754
        - 0.0
        - 0.011893171914095033
    par_iso_tau_j:
      threshold: 0.07934301714725206
      unit: N m
      fault_free_max: 0.052895344764834706
      dynamic:
        base: 0.00035339588013722184
        slopes:
        - 0.0
        - 0.023080131624889543
        - 0.0009385695664586296
        - 0.01123367783991545
        - 0.08328294281295238
    lim_u_dc:
      threshold: 0.12744140625
      unit: V
      fault_free_max: 0.0849609375
    obs_momentum:
      threshold: 9.909721090874672
      unit: N m
      fault_free_max: 6.606480727249782
      dynamic:
        base: 9.17144185952271
        slopes:
        - 0.0
        - 0.6883210887030703
        - 0.0
        - 0.0
        - 0.2561952586013427
    cusum_obs_q:
      threshold: 531.3972022730161
      unit: '-'
      fault_free_max: 354.26480151534406
    cusum_obs_tau_ext:
      threshold: 2459.997224591842
      unit: '-'
      fault_free_max: 1639.9981497278948
    cusum_obs_momentum:
      threshold: 3120.541892125183
      unit: '-'
      fault_free_max: 2080.3612614167887
    cusum_obs_tau_cmd:
      threshold: 22.11222134910205
      unit: '-'
      fault_free_max: 14.741480899401367
    cusum_obs_i1:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.827589740076438
    cusum_obs_i2:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6367222487352683
    cusum_obs_i3:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6521483428553291
    cusum_par_none:
      threshold: 34.13877576460722
      unit: '-'
      fault_free_max: 22.759183843071476
    cusum_par_iso_q:
      threshold: 34.37778931526137
      unit: '-'
      fault_free_max: 22.918526210174242
    cusum_par_iso_theta_m:
      threshold: 3.7121725223447255
      unit: '-'
      fault_free_max: 2.4747816815631505
    cusum_par_iso_tau_j:
      threshold: 31.845205155318776
      unit: '-'
      fault_free_max: 21.230136770212518
    cusum_lim_i_sum:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.42647058823529416
    cusum_lim_u_dc:
      threshold: 2.0
      unit: '-'
      fault_free_max: 0.6063218390804597
    cusum_est_n_rls:
      threshold: 140.808768129262
      unit: '-'
      fault_free_max: 93.87251208617467
    glr_obs_q:
      threshold: 19.870856577439817
      unit: '-'
      fault_free_max: 13.24723771829321
    glr_obs_tau_ext:
      threshold: 33.10483169642299
      unit: '-'
      fault_free_max: 22.069887797615326
    glr_obs_momentum:
      threshold: 40.580126416117594
      unit: '-'
      fault_free_max: 27.053417610745065
    glr_obs_tau_cmd:
      threshold: 9.90887372171427
      unit: '-'
      fault_free_max: 6.60591581447618
    glr_obs_i1:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.417510532254083
    glr_obs_i2:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.2974767433835668
    glr_obs_i3:
      threshold: 1.0
      unit: '-'
      fault_free_max: 0.3377917156159839
    glr_par_none:
      threshold: 16.05395025104196
      unit: '-'
      fault_free_max: 10.702633500694642
    glr_par_iso_q:
      threshold: 16.28991629513362
      unit: '-'
      fault_free_max: 10.859944196755746
    glr_par_iso_theta_m:
      threshold: 3.7012337609563595
      unit: '-'
      fault_free_max: 2.467489173970906
    glr_par_iso_tau_j:
      threshold: 14.773928031079961
      unit: '-'
      fault_free_max: 9.849285354053308
    glr_lim_i_sum:
      threshold: 1.9567834486736917
      unit: '-'
      fault_free_max: 1.3045222991157945
    glr_lim_u_dc:
      threshold: 2.5249238258025195
      unit: '-'
      fault_free_max: 1.683282550535013
    glr_est_n_rls:
      threshold: 16.286385785304223
      unit: '-'
      fault_free_max: 10.857590523536148
    spec_pos_amp:
      threshold: 0.006168593539004028
      unit: N m
      fault_free_max: 0.004112395692669352
    spec_dir_amp:
      threshold: 0.0064512247415882615
      unit: N m
      fault_free_max: 0.004300816494392175
