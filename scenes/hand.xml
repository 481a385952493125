<!-- hgjax two-finger hand: two opposing 4-DOF fingers fixed to a palm.

World frame: the object sits at the origin; the palm is above it (+z); the fingers hang
down (-z) at x = +-0.075 m and close toward each other in the x-z plane. Each finger has
one abduction hinge (about x: moves the tip along y) and three flexion hinges (about
+-y: curl the tip toward the other finger). Link lengths follow a human index finger
(proximal 50 mm, middle 32 mm, distal 25 mm plus a 6.5 mm rounded tip: a large hand); the site "tip_*"
is the very end of the fingertip, the point that touches. q = 0 is a straight finger;
the open hand and the closing motion are hgjax.scene.OPEN_POSE and CLOSE_DELTA.
-->
<mujoco model="hgjax_hand">
  <compiler angle="degree" autolimits="true"/>
  <option gravity="0 0 0"/>
  <default>
    <joint type="hinge" damping="0.05" armature="0.001"/>
    <geom type="capsule" rgba="0.85 0.7 0.6 1" contype="1" conaffinity="1"/>
    <default class="abduction"><joint axis="1 0 0" range="-20 20"/></default>
    <default class="mcp"><joint range="-45 90"/></default>
    <default class="pip"><joint range="0 100"/></default>
    <default class="dip"><joint range="0 80"/></default>
  </default>
  <asset>
    <material name="skin" rgba="0.85 0.7 0.6 1"/>
    <material name="object" rgba="0.3 0.5 0.8 1"/>
  </asset>
  <worldbody>
    <light pos="0 -0.3 0.4" dir="0 0.6 -0.8"/>
    <body name="palm" pos="0 0 0.085">
      <geom name="palm" type="box" size="0.09 0.03 0.008" material="skin"/>
      <!-- right finger: flexion about +y turns the tip toward -x -->
      <body name="r_base" pos="0.075 0 -0.01">
        <joint name="r_abd" class="abduction"/>
        <geom name="r_knuckle" type="sphere" size="0.009" material="skin"/>
        <body name="r_proximal">
          <joint name="r_mcp" class="mcp" axis="0 1 0"/>
          <geom name="r_proximal" fromto="0 0 0 0 0 -0.05" size="0.0085" material="skin"/>
          <body name="r_middle" pos="0 0 -0.05">
            <joint name="r_pip" class="pip" axis="0 1 0"/>
            <geom name="r_middle" fromto="0 0 0 0 0 -0.032" size="0.0075" material="skin"/>
            <body name="r_distal" pos="0 0 -0.032">
              <joint name="r_dip" class="dip" axis="0 1 0"/>
              <geom name="r_distal" fromto="0 0 0 0 0 -0.025" size="0.0065" material="skin"/>
              <site name="tip_r" pos="0 0 -0.0315" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
      <!-- left finger: the mirror image; flexion about -y turns the tip toward +x -->
      <body name="l_base" pos="-0.075 0 -0.01">
        <joint name="l_abd" class="abduction"/>
        <geom name="l_knuckle" type="sphere" size="0.009" material="skin"/>
        <body name="l_proximal">
          <joint name="l_mcp" class="mcp" axis="0 -1 0"/>
          <geom name="l_proximal" fromto="0 0 0 0 0 -0.05" size="0.0085" material="skin"/>
          <body name="l_middle" pos="0 0 -0.05">
            <joint name="l_pip" class="pip" axis="0 -1 0"/>
            <geom name="l_middle" fromto="0 0 0 0 0 -0.032" size="0.0075" material="skin"/>
            <body name="l_distal" pos="0 0 -0.032">
              <joint name="l_dip" class="dip" axis="0 -1 0"/>
              <geom name="l_distal" fromto="0 0 0 0 0 -0.025" size="0.0065" material="skin"/>
              <site name="tip_l" pos="0 0 -0.0315" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
