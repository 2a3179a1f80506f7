<?xml version="1.0"?>
<!-- hitl-cuas dialect: the messages the counter-drone SITL needs and MAVLink has no standard for.
     Sensor detections (several per message), effector and sensor commands, the simulation clock
     (lockstep step, reset with seed and scenario, trial status with outcome and rewards) and the
     red link's compact fleet setpoint. Everything else is common.xml. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>54</dialect>
  <enums>
    <enum name="CUAS_CLOCK_OP">
      <description>What a CUAS_CLOCK request asks of the simulation clock.</description>
      <entry value="0" name="CUAS_CLOCK_OP_STEP"><description>Advance one tick (lockstep) with the commands stamped with this tick.</description></entry>
      <entry value="1" name="CUAS_CLOCK_OP_RESET"><description>Start a new trial with the given seed and scenario.</description></entry>
      <entry value="2" name="CUAS_CLOCK_OP_QUERY"><description>Report the clock status without changing anything.</description></entry>
    </enum>
    <enum name="CUAS_CLOCK_STATE">
      <description>How the simulation clock answered a request.</description>
      <entry value="0" name="CUAS_CLOCK_STATE_OK"><description>The tick's batch precedes this status.</description></entry>
      <entry value="1" name="CUAS_CLOCK_STATE_INCOMPLETE"><description>Some commands of the tick have not arrived; resend them, then the step.</description></entry>
      <entry value="2" name="CUAS_CLOCK_STATE_STALE"><description>The request does not match the clock (wrong tick or old request id).</description></entry>
      <entry value="3" name="CUAS_CLOCK_STATE_ERROR"><description>The request could not be done (for example an unknown scenario).</description></entry>
      <entry value="4" name="CUAS_CLOCK_STATE_REALTIME"><description>Real-time mode: the clock ticks by itself.</description></entry>
    </enum>
    <enum name="CUAS_OUTCOME">
      <entry value="0" name="CUAS_OUTCOME_RUNNING"/>
      <entry value="1" name="CUAS_OUTCOME_SUCCESS"/>
      <entry value="2" name="CUAS_OUTCOME_DEFEAT"/>
      <entry value="3" name="CUAS_OUTCOME_TIMEOUT"/>
    </enum>
    <enum name="CUAS_ALLY_FLAGS" bitmask="true">
      <entry value="1" name="CUAS_ALLY_FUNCTIONAL"/>
      <entry value="2" name="CUAS_ALLY_RADAR_ON"/>
      <entry value="4" name="CUAS_ALLY_EMP_USED"/>
      <entry value="8" name="CUAS_ALLY_GCS_CONTROLLED"/>
      <entry value="16" name="CUAS_ALLY_RADAR_ACTIVE"/>
      <entry value="32" name="CUAS_ALLY_EO_ACTIVE"/>
      <entry value="64" name="CUAS_ALLY_RF_ACTIVE"/>
    </enum>
    <enum name="CUAS_EFFECTOR_FLAGS" bitmask="true">
      <entry value="1" name="CUAS_EFFECTOR_RADAR_ON"/>
      <entry value="2" name="CUAS_EFFECTOR_EMP"/>
      <entry value="4" name="CUAS_EFFECTOR_JAM"/>
      <entry value="8" name="CUAS_EFFECTOR_SPOOF"/>
      <entry value="16" name="CUAS_EFFECTOR_HACK"/>
    </enum>
    <enum name="MAV_CMD">
      <entry value="42650" name="MAV_CMD_CUAS_EFFECTOR" hasLocation="false" isDestination="false">
        <description>Fire (or hold) the ally's effectors for the next tick.</description>
        <param index="1" label="EMP" minValue="0" maxValue="1" increment="1">EMP (1 fire)</param>
        <param index="2" label="Jam" minValue="0" maxValue="1" increment="1">Jamming (1 on)</param>
        <param index="3" label="Spoof" minValue="0" maxValue="1" increment="1">GPS spoofing (1 on)</param>
        <param index="4" label="Hack" minValue="0" maxValue="1" increment="1">Hacking (1 on)</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
      <entry value="42651" name="MAV_CMD_CUAS_SENSOR" hasLocation="false" isDestination="false">
        <description>Set the ally's onboard sensors: radar on or off, EO rotation rate.</description>
        <param index="1" label="Radar" minValue="0" maxValue="1" increment="1">Radar (1 on)</param>
        <param index="2" label="EO rate" minValue="-1" maxValue="1">EO rotation rate as a fraction of its maximum</param>
        <param index="3">Empty</param>
        <param index="4">Empty</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="54000" name="CUAS_DETECTIONS">
      <description>Up to 48 detections of one endpoint's sensors in one tick, relative to each sensor's reported position, in units of res_mm.</description>
      <field type="uint32_t" name="tick">Tick of the scan.</field>
      <field type="uint16_t" name="res_mm" units="mm">Length of one unit of dx, dy.</field>
      <field type="uint8_t" name="part">Index of this message among the endpoint's detection messages of the tick.</field>
      <field type="uint8_t" name="parts">Number of detection messages of the endpoint in the tick.</field>
      <field type="uint8_t" name="count">Valid entries.</field>
      <field type="int16_t[48]" name="dx">East offset from the sensor.</field>
      <field type="int16_t[48]" name="dy">North offset from the sensor.</field>
      <field type="uint8_t[48]" name="info">Low 4 bits: the sensor slot of the endpoint (ally: 0 radar, 1 EO, 2 RF; ground radar: 0); high 4 bits: payload class + 1 (0 = not identified).</field>
    </message>
    <message id="54001" name="CUAS_ALLY_STATE">
      <description>Per-tick state of an ally that has no standard message (sent with LOCAL_POSITION_NED and ATTITUDE of the same tick).</description>
      <field type="uint32_t" name="tick">Tick of the state.</field>
      <field type="float" name="eo_rad" units="rad">EO camera angle relative to the heading.</field>
      <field type="double" name="reward">This ally's reward of the step that led to this tick.</field>
      <field type="uint8_t" name="flags" enum="CUAS_ALLY_FLAGS" display="bitmask">State flags.</field>
      <field type="uint8_t" name="det_parts">Number of CUAS_DETECTIONS messages of this ally in the tick.</field>
    </message>
    <message id="54002" name="CUAS_SENSOR_STATE">
      <description>Per-tick state of a ground sensor endpoint (a ground radar).</description>
      <field type="uint32_t" name="tick">Tick of the state.</field>
      <field type="float" name="x" units="m">Position east in the local frame.</field>
      <field type="float" name="y" units="m">Position north in the local frame.</field>
      <field type="float" name="heading_rad" units="rad">Centre of the field of view (0 = east, counter-clockwise).</field>
      <field type="uint8_t" name="active">1 when the sensor scanned this tick.</field>
      <field type="uint8_t" name="det_parts">Number of CUAS_DETECTIONS messages in the tick.</field>
    </message>
    <message id="54003" name="CUAS_ALLY_COMMAND">
      <description>The per-tick part of an ally's action that SET_POSITION_TARGET_LOCAL_NED does not carry.</description>
      <field type="uint32_t" name="tick">Tick the command is for.</field>
      <field type="float" name="eo_rate">EO rotation rate as a fraction of its maximum, [-1, 1].</field>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint8_t" name="flags" enum="CUAS_EFFECTOR_FLAGS" display="bitmask">Radar and effectors.</field>
    </message>
    <message id="54004" name="CUAS_SENSOR_COMMAND">
      <description>Per-tick command of a ground radar: its rotation rate.</description>
      <field type="uint32_t" name="tick">Tick the command is for.</field>
      <field type="float" name="rate">Rotation rate as a fraction of its maximum, [-1, 1].</field>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
    </message>
    <message id="54005" name="CUAS_CLOCK">
      <description>A request to the simulation clock: step (lockstep), reset with seed and scenario, or query.</description>
      <field type="uint64_t" name="seed">Seed of the reset.</field>
      <field type="uint32_t" name="request_id">Increasing per GCS session; a repeated id gets the same reply again.</field>
      <field type="uint32_t" name="tick">Step: the tick the commands are for (the clock's current tick).</field>
      <field type="uint16_t" name="n_commands">Step: how many command messages stamped with this tick were sent.</field>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint8_t" name="op" enum="CUAS_CLOCK_OP">What to do.</field>
      <field type="uint8_t" name="has_seed">Reset: 0 draws a fresh seed.</field>
      <field type="char[64]" name="scenario">Reset: scenario name or path (empty: keep the current one).</field>
    </message>
    <message id="54006" name="CUAS_TRIAL_STATUS">
      <description>The simulation clock's report, the last message of every tick's batch.</description>
      <field type="uint32_t" name="request_id">Request answered (0 in real time).</field>
      <field type="uint32_t" name="tick">Tick now reached.</field>
      <field type="double" name="team_reward">Team reward of the step that led here.</field>
      <field type="double" name="dt_s" units="s">Length of one tick.</field>
      <field type="uint16_t" name="n_allies">Ally vehicles in the trial (sysid 1..n).</field>
      <field type="uint16_t" name="n_sensors">Ground sensor endpoints in the trial.</field>
      <field type="uint16_t" name="neutralized">Enemies neutralized so far.</field>
      <field type="uint16_t" name="allies_lost">Allies no longer functional.</field>
      <field type="uint16_t" name="n_msgs">Messages of the tick's batch before this one.</field>
      <field type="uint8_t" name="outcome" enum="CUAS_OUTCOME">Outcome so far.</field>
      <field type="uint8_t" name="state" enum="CUAS_CLOCK_STATE">How the request was answered.</field>
      <extensions/>
      <field type="uint32_t" name="session">The swarm process's identity (drawn at its start): a new value is another swarm.</field>
      <field type="uint32_t" name="trial">The trial of that swarm (1 at its start, one more at every reset): a new value is another trial.</field>
    </message>
    <message id="54007" name="CUAS_FLEET_SETPOINT">
      <description>Red link: velocity setpoints of up to 30 consecutive vehicles (NED, m/s) in one message.</description>
      <field type="uint32_t" name="tick">Tick the setpoints are for.</field>
      <field type="float[30]" name="vn" units="m/s">North velocity.</field>
      <field type="float[30]" name="ve" units="m/s">East velocity.</field>
      <field type="uint16_t" name="first">Index of the first entry in the fleet (enemy index; its sysid is index + 1 where that fits).</field>
      <field type="uint8_t" name="count">Valid entries.</field>
    </message>
    <message id="54008" name="CUAS_SCENARIO">
      <description>The simulation clock's announcement of what it runs, so that a ground station learns its fleet from the link: sent after every reset and once a second, in parts; the parts' text, joined, is the scenario as compact JSON (every parameter the station needs), checked by its CRC-32.</description>
      <field type="uint64_t" name="seed">Seed of the trial.</field>
      <field type="uint32_t" name="session">The swarm process's identity (as in CUAS_TRIAL_STATUS).</field>
      <field type="uint32_t" name="trial">The trial of that swarm (as in CUAS_TRIAL_STATUS).</field>
      <field type="uint32_t" name="digest">CRC-32 of the whole scenario text.</field>
      <field type="float" name="speedup">Real time: simulated seconds per wall second; 0 in lockstep.</field>
      <field type="uint16_t" name="n_allies">Ally vehicles in the trial (sysid 1..n).</field>
      <field type="uint16_t" name="n_sensors">Ground sensor endpoints in the trial (sysid 201..200+n).</field>
      <field type="uint8_t" name="part">Index of this part.</field>
      <field type="uint8_t" name="parts">Number of parts.</field>
      <field type="char[32]" name="name">Scenario name.</field>
      <field type="char[180]" name="text">This part of the scenario text.</field>
    </message>
  </messages>
</mavlink>
