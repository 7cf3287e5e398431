<?xml version="1.0"?>
<!-- Reconstructed from flightgear-protocols.md section 2.2 (the [RUN] host-order vector). -->
<PropertyList>
 <generic>
  <output>
   <binary_mode>true</binary_mode>
   <byte_order>host</byte_order>
   <binary_footer>magic,0xDEADBEEF</binary_footer>
   <chunk><name>w</name><node>/test/word</node><type>word</type></chunk>
   <chunk><name>i</name><node>/test/int</node><type>int</type></chunk>
   <chunk><name>f</name><node>/test/float</node><type>float</type></chunk>
   <chunk><name>s</name><node>/test/string</node><type>string</type></chunk>
   <chunk><name>t</name><node>/test/bool</node><type>bool</type></chunk>
  </output>
 </generic>
</PropertyList>
