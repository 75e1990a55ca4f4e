<?xml version='1.0' encoding='UTF-8'?>
<!DOCTYPE PlotJuggler>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="joint">
   <Container>
    <DockSplitter orientation="-" count="5" sizes="0.200000;0.200000;0.200000;0.200000;0.200000">
     <DockArea name="link position (rad)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/sensors/link_encoder/link/position" color="#1f77b4" />
       <curve name="/joint/command/link/position" color="#ff7f0e" />
       <curve name="/joint/true/signals/q/position" color="#2ca02c" />
      </plot>
     </DockArea>
     <DockArea name="motor position (rad)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/sensors/motor_encoder/motor/position" color="#1f77b4" />
       <curve name="/joint/true/signals/theta_m/position" color="#ff7f0e" />
      </plot>
     </DockArea>
     <DockArea name="torques (N m)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/sensors/joint_torque/link/effort" color="#1f77b4" />
       <curve name="/joint/command/motor/effort" color="#ff7f0e" />
       <curve name="/joint/drive/state/tau_m_mean/position" color="#2ca02c" />
       <curve name="/joint/true/signals/tau_j/position" color="#d62728" />
      </plot>
     </DockArea>
     <DockArea name="currents (A)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/sensors/line_currents/vector/x" color="#1f77b4" />
       <curve name="/joint/sensors/line_currents/vector/y" color="#ff7f0e" />
       <curve name="/joint/sensors/line_currents/vector/z" color="#2ca02c" />
       <curve name="/joint/drive/state/i_q_drive/position" color="#d62728" />
       <curve name="/joint/drive/state/i_q_ref/position" color="#9467bd" />
      </plot>
     </DockArea>
     <DockArea name="bus voltage (V)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/sensors/bus_voltage/voltage" color="#1f77b4" />
       <curve name="/joint/true/signals/u_dc/position" color="#ff7f0e" />
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="residuals">
   <Container>
    <DockSplitter orientation="-" count="6" sizes="0.166667;0.166667;0.166667;0.166667;0.166667;0.166667">
     <DockArea name="limits: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/lim_i1_a/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/lim_i1_a/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/lim_i_sum_a/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/lim_i_sum_a/velocity" color="#d62728" />
      </plot>
     </DockArea>
     <DockArea name="estimation: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/est_k_nm_per_rad/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/est_k_nm_per_rad/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/est_k_rls_nm_per_rad/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/est_k_rls_nm_per_rad/velocity" color="#d62728" />
      </plot>
     </DockArea>
     <DockArea name="observers: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/obs_tau_ext_nm/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/obs_tau_ext_nm/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/obs_momentum_nm/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/obs_momentum_nm/velocity" color="#d62728" />
       <curve name="/joint/fdi/residuals/chg_obs_momentum_nm/position" color="#9467bd" />
       <curve name="/joint/fdi/residuals/chg_obs_momentum_nm/velocity" color="#8c564b" />
      </plot>
     </DockArea>
     <DockArea name="parity: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/par_none_nm/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/par_none_nm/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/par_iso_tau_j_nm/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/par_iso_tau_j_nm/velocity" color="#d62728" />
      </plot>
     </DockArea>
     <DockArea name="change: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/cusum_obs_q/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/cusum_obs_q/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/glr_obs_q/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/glr_obs_q/velocity" color="#d62728" />
      </plot>
     </DockArea>
     <DockArea name="signal: residual, threshold">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/sig_noise_tau_j/position" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/sig_noise_tau_j/velocity" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/sig_jump_tau_j/position" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/sig_jump_tau_j/velocity" color="#d62728" />
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="flags">
   <Container>
    <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
     <DockArea name="flags per method (1 = flagged)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/flags/limits/position" color="#1f77b4" />
       <curve name="/joint/fdi/flags/estimation/position" color="#ff7f0e" />
       <curve name="/joint/fdi/flags/observers/position" color="#2ca02c" />
       <curve name="/joint/fdi/flags/parity/position" color="#d62728" />
       <curve name="/joint/fdi/flags/change/position" color="#9467bd" />
       <curve name="/joint/fdi/flags/signal/position" color="#8c564b" />
       <curve name="/joint/fdi/flags/communication/position" color="#e377c2" />
      </plot>
     </DockArea>
     <DockArea name="flag per residual (1 = flagged)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <limitY />
       <curve name="/joint/fdi/residuals/lim_i1_a/effort" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/lim_i_sum_a/effort" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/est_k_nm_per_rad/effort" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/est_k_rls_nm_per_rad/effort" color="#d62728" />
       <curve name="/joint/fdi/residuals/obs_tau_ext_nm/effort" color="#9467bd" />
       <curve name="/joint/fdi/residuals/obs_momentum_nm/effort" color="#8c564b" />
       <curve name="/joint/fdi/residuals/chg_obs_momentum_nm/effort" color="#e377c2" />
       <curve name="/joint/fdi/residuals/par_none_nm/effort" color="#1f77b4" />
       <curve name="/joint/fdi/residuals/par_iso_tau_j_nm/effort" color="#ff7f0e" />
       <curve name="/joint/fdi/residuals/cusum_obs_q/effort" color="#2ca02c" />
       <curve name="/joint/fdi/residuals/glr_obs_q/effort" color="#d62728" />
       <curve name="/joint/fdi/residuals/sig_noise_tau_j/effort" color="#9467bd" />
       <curve name="/joint/fdi/residuals/sig_jump_tau_j/effort" color="#8c564b" />
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0" />
 </tabbed_widget>
 <use_relative_time_offset enabled="1" />
 <Plugins>
  <plugin ID="DataLoad MCAP">
   <parameters use_timestamp="1" clamp_large_arrays="0" max_array_size="500" selected_topics="/joint/sensors/link_encoder;/joint/sensors/motor_encoder;/joint/sensors/joint_torque;/joint/sensors/line_currents;/joint/sensors/bus_voltage;/joint/command;/joint/drive/state;/joint/true/signals;/joint/fdi/residuals;/joint/fdi/flags;/joint/fdi/verdict;/joint/faults/active;/diagnostics" />
  </plugin>
  <plugin ID="DataLoad ROS2 bags">
   <use_header_stamp value="true" />
   <discard_large_arrays value="false" />
   <max_array_size value="500" />
   <boolean_strings_to_number value="false" />
   <remove_suffix_from_strings value="false" />
   <selected_topics value="/joint/sensors/link_encoder;/joint/sensors/motor_encoder;/joint/sensors/joint_torque;/joint/sensors/line_currents;/joint/sensors/bus_voltage;/joint/command;/joint/drive/state;/joint/true/signals;/joint/fdi/residuals;/joint/fdi/flags;/joint/fdi/verdict;/joint/faults/active;/diagnostics" />
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles />
 <customMathEquations />
 <snippets />
</root>
