# FDI thresholds: margin x the largest |residual| over the fault-free runs listed.
# Regenerate with: fdi_calibrate <fault-free bags or simulated runs> --out <file>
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
    est_n_rls:
      threshold: 0.7355669179579252
      unit: '-'
      fault_free_max: 0.49037794530528345
    obs_tau_d:
      threshold: 0.36135609197840424
      unit: N m
      fault_free_max: 0.24090406131893616
    obs_tau_m:
      threshold: 0.2790139415826141
      unit: N m
      fault_free_max: 0.1860092943884094
    obs_tau_f:
      threshold: 0.1810560419522528
      unit: N m
      fault_free_max: 0.12070402796816854
    obs_tau_ext:
      threshold: 10.880528354208584
      unit: N m
      fault_free_max: 7.253685569472389
    obs_tau_cmd:
      threshold: 0.008427226668951626
      unit: N m
      fault_free_max: 0.0056181511126344175
    obs_q:
      threshold: 0.00042540892750601855
      unit: rad
      fault_free_max: 0.00028360595167067904
    obs_i1:
      threshold: 0.31833594673284327
      unit: A
      fault_free_max: 0.21222396448856218
      threshold_no_trace: 3.001144140991096
    obs_i2:
      threshold: 0.3031560666033589
      unit: A
      fault_free_max: 0.20210404440223928
      threshold_no_trace: 2.981616371728266
    obs_i3:
      threshold: 0.31765900148951576
      unit: A
      fault_free_max: 0.21177266765967717
      threshold_no_trace: 2.981564858816131
    par_none:
      threshold: 0.07902738117544858
      unit: N m
      fault_free_max: 0.05268492078363239
    par_iso_i1:
      threshold: 0.08013788057415697
      unit: N m
      fault_free_max: 0.05342525371610464
    par_iso_i2:
      threshold: 0.08057586129051067
      unit: N m
      fault_free_max: 0.053717240860340444
    par_iso_i3:
      threshold: 0.07949470347431795
      unit: N m
      fault_free_max: 0.05299646898287863
    par_iso_q:
      threshold: 0.07902513764894412
      unit: N m
      fault_free_max: 0.05268342509929608
    par_iso_theta_m:
      threshold: 0.19669207058559268
      unit: N m
      fault_free_max: 0.1311280470570618
    par_iso_tau_j:
      threshold: 0.07934301714725206
      unit: N m
      fault_free_max: 0.052895344764834706
