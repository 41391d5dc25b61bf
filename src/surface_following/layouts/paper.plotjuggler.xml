<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout of the paper's figures for a bag of ./sf experiment
     (bags/<sweep>/<run>/<run>.mcap). How to open it: docs/layouts.md. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="paper" containers="1">
   <Container>
    <DockSplitter orientation="|" count="2" sizes="0.62;0.38">
     <DockSplitter orientation="-" count="4" sizes="0.28;0.2;0.32;0.2">
      <DockArea name="Fig. 4 — tip and desired tip from the true wall [mm] (set zeta_mm)">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <limitY/>
        <curve name="fig4: tip from the true wall [mm]" color="#1f77b4"/>
        <curve name="fig4: desired tip from the true wall [mm]" color="#ff7f0e"/>
       </plot>
      </DockArea>
      <DockArea name="Normal position error nᵀ(x − x_d) [m] (surface_controller)">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <limitY/>
        <curve name="/surface_controller/normal/vector/x" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="Fig. 5 — normal force [N]">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <limitY/>
        <curve name="fig5: true f_n [N]" color="#000000"/>
        <curve name="/surface_controller/normal/vector/y" color="#1f77b4"/>
        <curve name="fig5: desired f_nd [N]" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="Phase: status level (0 OK, 2 SAFE_STOP) and counters; the phase name is a string">
       <plot mode="TimeSeries" style="Steps" flip_x="false" flip_y="false">
        <limitY/>
        <curve name="/phase_supervisor/status/host/phase_supervisor/level" color="#d0021b"/>
        <curve name="/phase_supervisor/status/host/phase_supervisor/force_limit_events" color="#f5a623"/>
        <curve name="/phase_supervisor/status/host/phase_supervisor/unplanned_contacts" color="#4a90d9"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockArea name="Fig. 6 — Cartesian path, y over x [m] (base frame)">
      <plot mode="XYPlot" style="Lines" flip_x="false" flip_y="false">
       <limitY/>
       <curve name="/surface_controller/desired_tip/point/[x;y]" color="#ff7f0e" curve_x="/surface_controller/desired_tip/point/x" curve_y="/surface_controller/desired_tip/point/y"/>
       <curve name="/arm_sim/tip/point/[x;y]" color="#1f77b4" curve_x="/arm_sim/tip/point/x" curve_y="/arm_sim/tip/point/y"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <customMathEquations>
  <snippet name="fig4: tip from the true wall [mm]" language="lua">
   <global>-- the wall of config/paper.yaml: wall_d_m, wall_alpha_deg; zeta_mm is the run's
-- (arm_sim parameter, in the bag's params.yaml): edit it for a run with zeta != 0
d_m = 0.55
alpha = math.rad(0.0)
zeta_mm = 0.0</global>
   <function>-- signed distance from the true wall along n = (cos a, sin a), > 0 inside
return 1000.0 * ((value - d_m) * math.cos(alpha) + v1 * math.sin(alpha)) + zeta_mm</function>
   <linked_source>/arm_sim/tip/point/x</linked_source>
   <additional_sources>
    <v1>/arm_sim/tip/point/y</v1>
   </additional_sources>
  </snippet>
  <snippet name="fig4: desired tip from the true wall [mm]" language="lua">
   <global>-- as for the tip: wall_d_m, wall_alpha_deg of config/paper.yaml, the run's zeta_mm
d_m = 0.55
alpha = math.rad(0.0)
zeta_mm = 0.0</global>
   <function>return 1000.0 * ((value - d_m) * math.cos(alpha) + v1 * math.sin(alpha)) + zeta_mm</function>
   <linked_source>/surface_controller/desired_tip/point/x</linked_source>
   <additional_sources>
    <v1>/surface_controller/desired_tip/point/y</v1>
   </additional_sources>
  </snippet>
  <snippet name="fig5: true f_n [N]" language="lua">
   <global>-- wall_alpha_deg of config/paper.yaml
alpha = math.rad(0.0)</global>
   <function>-- the wall's force on the tool is -f_n n (docs/conventions.md)
return -(value * math.cos(alpha) + v1 * math.sin(alpha))</function>
   <linked_source>/arm_sim/contact_wrench/wrench/force/x</linked_source>
   <additional_sources>
    <v1>/arm_sim/contact_wrench/wrench/force/y</v1>
   </additional_sources>
  </snippet>
  <snippet name="fig5: desired f_nd [N]" language="lua">
   <global>-- desired_force_n of config/paper.yaml
f_nd = 45.0</global>
   <function>return f_nd</function>
   <linked_source>/surface_controller/normal/vector/y</linked_source>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
