<mujoco model="moghs_robot">
  <compiler angle="radian"/>

  <option timestep="0.00416667" integrator="implicitfast">
    <flag filterparent="disable"/>
  </option>

  <worldbody>
    <geom name="floor" size="5 5 0.1" type="plane" priority="1" friction="0.45 0 0" rgba="0.8 0.8 0.8 1"/>
    <light name="sun" pos="0 0 3"/>
    <frame name="roboGrammar_frame" quat="0.707107 0.707107 0 0">
      <body name="link0" pos="-0.12 0.0451703 0" quat="0 0 1 0">
        <inertial pos="0 0 0" mass="0.15" diaginertia="0.0002025 0.00082125 0.00082125"/>
        <joint name="root" type="free"/>
        <geom name="geom0" size="0.045 0.075" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
        <body name="link1" pos="0.075 0 0">
          <inertial pos="0.075 0 0" mass="0.15" diaginertia="0.0002025 0.00082125 0.00082125"/>
          <geom name="geom1" size="0.045 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
          <body name="link2" pos="0.15 0 0">
            <inertial pos="0.075 0 0" mass="0.15" diaginertia="0.0002025 0.00082125 0.00082125"/>
            <joint name="joint2" limited="false"/>
            <geom name="geom2" size="0.045 0.075" pos="0.075 0 0" quat="0.707107 0 0.707107 0" type="capsule" friction="0.81 0 0" rgba="0.45 0.5 0.55 1" mass="0"/>
          </body>
        </body>
      </body>
    </frame>
  </worldbody>

  <contact>
    <exclude body1="link1" body2="link2"/>
  </contact>
</mujoco>
