// The service's upload page (service/*.html): a busy indicator and drag-and-drop over
// the plain multipart form, which works without this script.
for (const f of document.querySelectorAll('form.upload')) {
  f.addEventListener('submit', () => { f.classList.add('sending'); f.querySelector('button').disabled = true; });
  const zone = f.querySelector('.drop'), input = f.querySelector('input[name=motion]');
  const skel = f.querySelector('input[name=skeleton]');
  zone.addEventListener('dragover', e => { e.preventDefault(); zone.classList.add('over'); });
  zone.addEventListener('dragleave', () => zone.classList.remove('over'));
  zone.addEventListener('drop', e => {
    e.preventDefault(); zone.classList.remove('over');
    for (const file of e.dataTransfer.files) {
      const t = new DataTransfer(); t.items.add(file);
      // The skeleton suffixes come from the formats table, through the input's accept list.
      const isSkel = skel.accept.split(',').some(s => s && file.name.toLowerCase().endsWith(s));
      (isSkel ? skel : input).files = t.files;
    }
  });
}
